"""The map's quality as the evaluation runner and the explorer measure it: the rows it measures are
the planner's own S_t, perfect depth rebuilds the true surface (precision near 1), the numbers are
recomputed here from those rows, and measuring decides nothing."""

import numpy as np
import pytest

from evaluation.config import CoverageConfig, DiagnosticsConfig
from evaluation.explorer_log import ExplorerGroundTruth
from evaluation.learning_diagnostics import MAP_KEYS
from evaluation.reconstruction_quality import distances_to_cloud, distances_to_surface, surface_mesh
from evaluation.runner import ground_truth_points, run_trajectory
from models.networks import Networks
from workers.explorer import Explorer
from workers.planner import MacaronsPlanner

from explorer_fixtures import castle, explorer_config, models_config
from test_explorer_planner import evaluation_config


def flown(perfect_depth: bool, **extra):
    scene = castle()
    config = evaluation_config("random", diagnostics_every=2, **extra)
    models = models_config()
    planner = MacaronsPlanner(explorer_config(proxies=800), models, Networks.fresh(models, 0),
                              perfect_depth=perfect_depth, max_frames=1 + config.steps * config.frames_per_step)
    points = ground_truth_points(scene, config, 0)
    trajectory = run_trajectory(scene, planner, points, int(scene.start_poses[0]), config, seed=3, keep_map=True)
    return scene, config, planner, points, trajectory


@pytest.mark.parametrize("perfect_depth", [False, True])
def test_the_runner_measures_the_planners_own_map(perfect_depth):
    scene, config, planner, points, trajectory = flown(perfect_depth)
    surface = planner.reconstruction.surface
    kept = trajectory.surface_map
    assert kept.count == surface.count > 0
    np.testing.assert_array_equal(kept.points, surface.points[:surface.count])
    reconstruction = trajectory.diagnostics["reconstruction"]
    assert [s["step"] for s in reconstruction["steps"]] == [0, 2, 3]
    assert all(a["points"] <= b["points"] for a, b in zip(reconstruction["steps"], reconstruction["steps"][1:]))
    final = reconstruction["final"]
    assert final["points"] == surface.count           # the runner's last decision saw every frame it perceived
    # Recomputed from the rows: every stride-th against the true surface (ground included), the
    # coverage's points against all of them.
    world = surface.points[:surface.count].astype(np.float64) * scene.box.diagonal
    stride = reconstruction["sample_stride"]
    to_surface = distances_to_surface(world[::stride], surface_mesh(scene.surface_triangles(include_ground=True)))
    to_cloud = distances_to_cloud(points.points, world)
    tau = config.reconstruction_tau * scene.box.diagonal
    assert final["sampled"] == len(world[::stride])
    assert final["precision"]["0.5%"] == pytest.approx(np.mean(to_surface <= tau))
    assert final["recall"]["0.5%"] == pytest.approx(np.mean(to_cloud <= tau))
    values = [trajectory.diagnostics[key] for key in MAP_KEYS]
    assert values == [final["precision"]["0.5%"], final["recall"]["0.5%"], final["fscore"]["0.5%"],
                      final["chamfer"]]
    bins = final["precision_by_depth"]
    assert sum(b["sampled"] for b in bins) == final["sampled"]
    if perfect_depth:
        assert final["precision"]["0.5%"] > 0.99           # the renderer's depth: points on the surface
        assert all(b["precision"] > 0.99 for b in bins if b["sampled"])
    else:
        assert final["precision"]["2%"] < 0.9              # fresh networks' depth
    off = run_trajectory(scene, planner, points, int(scene.start_poses[0]),
                         evaluation_config("random", diagnostics_every=0), seed=3)
    np.testing.assert_array_equal(off.pose_indices, trajectory.pose_indices)   # measuring decides nothing


def test_the_explorer_measures_its_map_every_frame_included():
    scene = castle()
    steps = 4
    coverage = CoverageConfig(variant="visibility", n_points=1500, sensor_range=1.0, depth_tolerance=0.005,
                              cover_distance=0.03)
    log = ExplorerGroundTruth(None, DiagnosticsConfig(every=2, coverage=coverage), seed=0, steps=steps,
                              depth_range=1.0, map_capacity=None)
    diagnostics = log.diagnostics(scene, 0)
    models = models_config()
    explorer = Explorer(explorer_config(steps=steps, proxies=600), models, Networks.fresh(models, 0),
                        depth="ground_truth")
    result = explorer.run(scene, int(scene.start_poses[0]), seed=2, diagnostics=diagnostics)
    surface = result.reconstruction.surface
    reconstruction = result.diagnostics["reconstruction"]
    # The explorer integrates its last flight after its last decision: the final measure holds it.
    assert reconstruction["steps"][-1]["points"] < reconstruction["final"]["points"] == surface.count
    assert reconstruction["sample_stride"] == 1 and reconstruction["final"]["sampled"] == surface.count
    np.testing.assert_array_equal(diagnostics.map.points, surface.points[:surface.count])
    assert reconstruction["final"]["precision"]["0.5%"] > 0.99
    summary = log.summary(scene, 0, result.pose_indices, result.diagnostics)
    assert all(summary[key] is not None for key in MAP_KEYS)     # the run's CSV and TensorBoard get them
