"""benchmarks/gain_ceiling.py counts a candidate's pseudo-GT gain as the explorer counts a captured
frame's (Reconstruction.perceive with perfect depth), without changing the trajectory."""

import sys
from pathlib import Path

import numpy as np

from models.networks import Networks
from workers.depth_source import GroundTruthDepth
from workers.reconstruction import Reconstruction

from explorer_fixtures import castle, explorer_config, models_config

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from gain_ceiling import candidate_pseudo_gain  # noqa: E402


def test_candidate_gain_equals_what_perceive_counts_and_changes_nothing():
    scene = castle()
    models = models_config()
    # Every kept pixel back-projected: both counts see the same points, whatever their draws.
    recon = Reconstruction(scene.box, scene.K, scene.height, scene.width, explorer_config(point_fraction=1.0),
                           models, Networks.fresh(models, 0), GroundTruthDepth(), seed=0)
    start = int(scene.start_poses[0])
    first = scene.render_pose(start)
    recon.integrate([recon.perceive(first)])
    surface_rows = recon.surface.count
    # A frame already in S_t adds nothing.
    assert candidate_pseudo_gain(recon, first, None) == 0
    gains = []
    for neighbour in scene.neighbours(start)[:3]:
        frame = scene.render_pose(int(neighbour))
        counted = candidate_pseudo_gain(recon, frame, None)
        assert recon.surface.count == surface_rows
        gains.append((counted, recon.perceive(frame, keep_as_source=False).gain))
    gains = np.array(gains)
    np.testing.assert_array_equal(gains[:, 0], gains[:, 1])
    assert gains[:, 0].max() > 0
