"""The learning diagnostics as the explorer and the evaluation runner feed them: what they
measure is recomputed here from the scene (ground-truth depth gives no depth error, the true
gains are the coverage the candidates' pose frames would add to the trajectory's so far)."""

import numpy as np
import pytest
from scipy.stats import spearmanr

from evaluation.config import CoverageConfig
from evaluation.coverage import CoverageLengths, CoverageTracker, seen_by_frame
from evaluation.learning_diagnostics import TrajectoryDiagnostics, diagnosed_step
from evaluation.runner import ground_truth_points, run_trajectory
from evaluation.surface_points import sample_surface_points
from workers.explorer import Explorer
from models.networks import Networks
from workers.planner import MacaronsPlanner

from explorer_fixtures import castle, explorer_config, models_config
from test_explorer_planner import evaluation_config

COVERAGE = CoverageConfig(variant="visibility", n_points=1500, sensor_range=1.0, depth_tolerance=0.005,
                          cover_distance=0.03)


def test_the_cadence_is_every_n_steps_and_the_last():
    assert [s for s in range(10) if diagnosed_step(s, 4, 10)] == [0, 4, 8, 9]
    assert [s for s in range(10) if diagnosed_step(s, 1, 10)] == list(range(10))
    assert not any(diagnosed_step(s, 0, 10) for s in range(10))


def true_gains_from_scratch(scene, points, lengths, pose_indices, step, candidates):
    """Coverage of the pose frames up to `step` (start included), then what each candidate's
    pose frame adds: recomputed frame by frame, no tracker."""
    covered = np.zeros(len(points.points), bool)
    for pose in pose_indices[:step + 1]:
        frame = scene.render_pose(int(pose))
        covered |= seen_by_frame(points.points, frame.depth, frame.world_T_cam, scene.K, lengths,
                                 COVERAGE.variant, points.outward)
    gains = []
    for candidate in candidates:
        frame = scene.render_pose(int(candidate))
        seen = seen_by_frame(points.points, frame.depth, frame.world_T_cam, scene.K, lengths, COVERAGE.variant,
                             points.outward)
        gains.append(int(np.count_nonzero(seen & ~covered)))
    return gains


def test_explorer_diagnostics_with_ground_truth_depth():
    scene = castle()
    steps = 5
    points = sample_surface_points(scene.surface_triangles(), scene.box, COVERAGE.n_points, 0, inside=scene.inside)
    lengths = CoverageLengths.from_config(COVERAGE, scene.box.diagonal)
    diagnostics = TrajectoryDiagnostics(scene, CoverageTracker(points.points, scene.K, lengths, COVERAGE.variant,
                                                               points.outward), every=2, steps=steps)
    models = models_config()
    explorer = Explorer(explorer_config(steps=steps, proxies=600), models, Networks.fresh(models, 0),
                        depth="ground_truth")
    result = explorer.run(scene, int(scene.start_poses[0]), seed=2, diagnostics=diagnostics)
    summary = result.diagnostics
    # The renderer's own depth, normalised and back: no error but float32 rounding.
    assert summary["depth_abs_rel"] < 1e-6 and summary["depth_delta1"] == 1.0
    assert summary["depth_frames"] == 1 + steps * explorer.config.frames_per_step
    assert [d["step"] for d in summary["decisions"]] == [0, 2, 4]
    inside = scene.inside(result.reconstruction.proxies.points * scene.box.diagonal)
    for decision in summary["decisions"]:
        step = decision["step"]
        assert set(decision["candidates"]) <= set(scene.neighbours(int(result.pose_indices[step])).tolist())
        assert int(result.pose_indices[step + 1]) in decision["candidates"]
        assert decision["true_gains"] == true_gains_from_scratch(scene, points, lengths, result.pose_indices, step,
                                                                 decision["candidates"])
        if decision["gain_spearman"] is not None:
            expected = spearmanr(decision["predicted_gains"], decision["true_gains"]).statistic
            assert decision["gain_spearman"] == pytest.approx(expected)
        assert decision["inside_fraction"] == pytest.approx(inside.mean())
    assert 0 < inside.mean() < 1 and summary["occupancy_auroc"] is not None
    assert result.timings["diagnostics"] > 0


@pytest.mark.parametrize("perfect_depth", [False, True])
def test_the_runner_diagnoses_the_learned_planner(perfect_depth):
    scene = castle()
    config = evaluation_config("random", diagnostics_every=2)
    models = models_config()
    planner = MacaronsPlanner(explorer_config(proxies=800), models, Networks.fresh(models, 0),
                              perfect_depth=perfect_depth, max_frames=1 + config.steps * config.frames_per_step)
    points = ground_truth_points(scene, config, 0)
    trajectory = run_trajectory(scene, planner, points, int(scene.start_poses[0]), config, seed=3)
    summary = trajectory.diagnostics
    assert [d["step"] for d in summary["decisions"]] == [0, 2, 3]          # steps = 4
    # The planner perceives the frames flown before each decision: all but the last flight's;
    # the RGB planner's start frame has no earlier frame to take depth from.
    assert summary["depth_frames"] == 1 + (config.steps - 1) * config.frames_per_step - (0 if perfect_depth else 1)
    if perfect_depth:
        assert summary["depth_abs_rel"] < 1e-6 and summary["depth_delta1"] == 1.0
    else:
        assert summary["depth_abs_rel"] > 0.01         # fresh networks
    lengths = CoverageLengths.from_config(config.coverage, scene.box.diagonal)
    for decision in summary["decisions"]:
        step = decision["step"]
        neighbours = scene.neighbours(int(trajectory.pose_indices[step]))
        assert set(decision["candidates"]) <= set(neighbours.tolist())
        assert int(trajectory.pose_indices[step + 1]) in decision["candidates"]
        covered = np.zeros(len(points.points), bool)
        for pose in trajectory.pose_indices[:step + 1]:
            frame = scene.render_pose(int(pose))
            covered |= seen_by_frame(points.points, frame.depth, frame.world_T_cam, scene.K, lengths,
                                     config.coverage.variant, points.outward)
        for candidate, gain in zip(decision["candidates"], decision["true_gains"]):
            frame = scene.render_pose(candidate)
            seen = seen_by_frame(points.points, frame.depth, frame.world_T_cam, scene.K, lengths,
                                 config.coverage.variant, points.outward)
            assert gain == np.count_nonzero(seen & ~covered)
    off = run_trajectory(scene, planner, points, int(scene.start_poses[0]),
                         evaluation_config("random", diagnostics_every=0), seed=3)
    assert off.diagnostics is None
    np.testing.assert_array_equal(off.pose_indices, trajectory.pose_indices)   # diagnosing decides nothing
