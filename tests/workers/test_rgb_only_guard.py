"""The RGB-only guarantee of training: no ground truth reaches a network input, a stored
record (hence a loss: the learner replays only records) or a decision, with or without the
learning diagnostics, which are the one reader of ground truth beside the explorer.

Four flights of the same seeded trajectory with the depth network:
- the clean scene, no diagnostics (the reference);
- the clean scene, diagnostics at every decision (the most they can do);
- a poisoned scene (renders' depth NaN and mask all True, Scene.inside a coin toss, and
  the diagnostics reading that same poison), diagnostics on;
- a scene whose depth, mask, inside and geometry raise when read, no diagnostics.
Every StepRecord and every tensor fed to the three networks must be bit-identical.
"""

import functools

import numpy as np
import pytest
import torch

from evaluation.config import CoverageConfig
from evaluation.coverage import CoverageLengths, CoverageTracker
from evaluation.learning_diagnostics import DIAGNOSTIC_KEYS, TrajectoryDiagnostics
from evaluation.surface_points import sample_surface_points
from scenes.types import Frame
from workers.explorer import Explorer
from models.networks import Networks

from explorer_fixtures import castle, explorer_config, models_config

STEPS = 4
COVERAGE = CoverageConfig(variant="visibility", n_points=1500, sensor_range=1.0, depth_tolerance=0.005,
                          cover_distance=0.03)


class RGBOnlyFrame:
    """A frame whose ground truth raises when read."""

    def __init__(self, frame):
        self.rgb = frame.rgb
        self.world_T_cam = frame.world_T_cam

    @property
    def depth(self):
        raise AssertionError("the decision path read Frame.depth")

    @property
    def mask(self):
        raise AssertionError("the decision path read Frame.mask")


class RGBOnlyScene:
    def __init__(self, scene):
        self.scene = scene

    def __getattr__(self, name):
        if name in ("inside", "surface_triangles", "geometry", "mesh", "renderer"):
            raise AssertionError(f"the decision path read Scene.{name}")
        return getattr(self.scene, name)

    def render(self, world_T_cam):
        return RGBOnlyFrame(self.scene.render(world_T_cam))

    def render_pose(self, index):
        return RGBOnlyFrame(self.scene.render_pose(index))


class PoisonedScene:
    """The scene with its ground truth replaced: renders' depth NaN and mask all True,
    inside() a seeded coin toss. Whatever reads them carries the poison on."""

    def __init__(self, scene):
        self.scene = scene
        self.coins = np.random.default_rng(7)

    def __getattr__(self, name):
        return getattr(self.scene, name)

    @staticmethod
    def _poison(frame):
        return Frame(rgb=frame.rgb, depth=np.full(frame.depth.shape, np.nan, np.float32),
                     mask=np.ones(frame.mask.shape, bool), world_T_cam=frame.world_T_cam)

    def render(self, world_T_cam):
        return self._poison(self.scene.render(world_T_cam))

    def render_pose(self, index):
        return self._poison(self.scene.render_pose(index))

    def inside(self, points):
        return self.coins.random(len(points)) < 0.5


def diagnostics_for(scene, ground_truth_scene):
    """Diagnostics of every decision (every=1), reading ground truth from ground_truth_scene."""
    clean = castle()
    points = sample_surface_points(clean.surface_triangles(), clean.box, COVERAGE.n_points, 0, inside=clean.inside)
    tracker = CoverageTracker(points.points, clean.K, CoverageLengths.from_config(COVERAGE, clean.box.diagonal),
                              COVERAGE.variant, points.outward)
    return TrajectoryDiagnostics(ground_truth_scene, tracker, every=1, steps=STEPS)


def fly(scene, diagnostics=None):
    """One seeded trajectory with fresh networks; returns (result, every network input as bytes)."""
    models = models_config()
    networks = Networks.fresh(models, 0)
    inputs = []

    def capture(name):
        def hook(module, args, kwargs):
            tensors = [a for a in list(args) + list(kwargs.values()) if isinstance(a, torch.Tensor)]
            inputs.append((name, [(t.dtype, tuple(t.shape), t.detach().numpy().tobytes()) for t in tensors]))
        return hook

    for name in ("depth", "occupancy", "coverage"):
        getattr(networks, name).register_forward_pre_hook(capture(name), with_kwargs=True)
    explorer = Explorer(explorer_config(steps=STEPS, proxies=500), models, networks)
    result = explorer.run(scene, int(castle().start_poses[0]), seed=3, diagnostics=diagnostics)
    return result, inputs


def record_bytes(record):
    return {name: (np.asarray(value).dtype, np.asarray(value).shape, np.asarray(value).tobytes())
            for name, value in vars(record).items()}


@functools.lru_cache(maxsize=None)
def flight(name):
    """Each flight once per session, and on its own: one that raises fails only its tests."""
    scene = castle()
    if name == "reference":
        return fly(scene)
    if name == "diagnosed":
        return fly(scene, diagnostics_for(scene, scene))
    if name == "poisoned":
        poisoned = PoisonedScene(scene)
        return fly(poisoned, diagnostics_for(poisoned, poisoned))
    if name == "raising":
        return fly(RGBOnlyScene(scene))
    raise ValueError(name)


def test_the_explorer_flies_from_rgb_alone():
    result, _ = flight("raising")
    scene = castle()
    assert len(result.pose_indices) == STEPS + 1
    for before, after in zip(result.pose_indices[:-1], result.pose_indices[1:]):
        assert after in scene.neighbours(int(before))
    assert result.reconstruction.surface.count > 0
    assert all(r.depth.max() > 0 for r in result.records)


@pytest.mark.parametrize("name", ["diagnosed", "poisoned", "raising"])
def test_ground_truth_reaches_no_record_and_no_network_input(name):
    reference, reference_inputs = flight("reference")
    result, inputs = flight(name)
    np.testing.assert_array_equal(result.pose_indices, reference.pose_indices)
    assert len(result.records) == len(reference.records) == STEPS
    for mine, theirs in zip(result.records, reference.records):
        assert record_bytes(mine) == record_bytes(theirs)
    assert len(inputs) == len(reference_inputs) > 0
    assert {name for name, _ in inputs} == {"depth", "occupancy", "coverage"}
    assert inputs == reference_inputs


def test_the_diagnostics_did_read_the_ground_truth():
    """The control that makes the test above able to fail: with clean ground truth the
    diagnostics measure every frame and decision; with the poison they saw the poison."""
    clean = flight("diagnosed")[0].diagnostics
    poisoned = flight("poisoned")[0].diagnostics
    assert clean["depth_frames"] == 1 + STEPS * explorer_config().frames_per_step
    assert [d["step"] for d in clean["decisions"]] == list(range(STEPS))
    assert all(clean[key] is not None for key in DIAGNOSTIC_KEYS[:4])
    assert 0 <= clean["depth_delta1"] <= 1 and clean["depth_abs_rel"] >= 0
    assert any(sum(d["true_gains"]) > 0 for d in clean["decisions"])
    # NaN depth leaves no valid pixel and no true gain; the coin-toss inside moves the AUROC.
    assert poisoned["depth_abs_rel"] is None and poisoned["depth_frames"] == 0
    assert all(sum(d["true_gains"]) == 0 for d in poisoned["decisions"]) and poisoned["gain_spearman"] is None
    assert poisoned["occupancy_auroc"] != clean["occupancy_auroc"]
    assert flight("reference")[0].diagnostics is None
