import numpy as np
import pytest

from evaluation.baselines import GreedyOracle, RandomWalk
from evaluation.coverage import CoverageLengths, coverage_curve
from macarons_contracts.policy import Observation, Policy
from evaluation.runner import evaluate, ground_truth_points, run_trajectory
from tests.evaluation.scenes_for_tests import blocks_scene, small_config


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return blocks_scene(tmp_path_factory.mktemp("blocks"))


class Recorder(Policy):
    """Always the first candidate; records what it was shown."""

    name = "random"  # a known name, so reports accept it
    needs_frames = True
    uses_ground_truth = False

    def __init__(self):
        self.seen = []

    def reset(self, box, seed):
        self.seen.clear()

    def choose(self, observation: Observation, candidates: np.ndarray) -> int:
        self.seen.append((observation, candidates.copy()))
        return int(candidates[0])


def test_trajectory_shapes_flight_and_coverage_match_an_independent_curve(scene):
    config = small_config(steps=5, frames_per_step=3)
    points = ground_truth_points(scene, config, 0)
    start = int(scene.start_poses[0])
    trajectory = run_trajectory(scene, Recorder(), points, start, config, seed=1)
    assert trajectory.pose_indices.shape == (6,)
    assert trajectory.frame_world_T_cam.shape == (1 + 5 * 3, 4, 4)
    assert trajectory.frame_is_pose.tolist() == [True] + [False, False, True] * 5
    # each pose frame is exactly the grid pose; each step goes to a neighbour
    pose_frames = trajectory.frame_world_T_cam[trajectory.frame_is_pose]
    assert np.allclose(pose_frames, scene.pose_grid.world_T_cam(trajectory.pose_indices))
    for before, after in zip(trajectory.pose_indices[:-1], trajectory.pose_indices[1:]):
        assert after in scene.neighbours(int(before))
    # coverage equals the union computed from scratch on freshly rendered pose frames
    frames = [scene.render_pose(int(i)) for i in trajectory.pose_indices]
    lengths = CoverageLengths.from_config(config.coverage, scene.box.diagonal)
    expected = coverage_curve(points.points, [f.depth for f in frames],
                              [f.world_T_cam for f in frames], scene.K, lengths, "visibility",
                              points.outward)
    assert np.allclose(trajectory.coverage, expected)
    assert trajectory.auc == pytest.approx(expected.mean())


def test_rgb_only_policies_never_receive_depth_or_the_scene(scene):
    config = small_config(steps=3, frames_per_step=2)
    points = ground_truth_points(scene, config, 0)
    recorder = Recorder()
    run_trajectory(scene, recorder, points, int(scene.start_poses[0]), config, seed=1)
    observation, candidates = recorder.seen[1]
    assert observation.scene is None and observation.ground_truth is None
    assert len(observation.frames) == 2  # one interpolated frame, then the pose frame
    for frame in observation.frames:
        assert np.all(np.isnan(frame.depth)) and not frame.mask.any()
        assert frame.rgb.shape == (scene.height, scene.width, 3) and frame.rgb.any()
    assert np.allclose(observation.frames[-1].world_T_cam,
                       scene.pose_grid.world_T_cam(observation.pose_index))
    assert np.allclose(observation.candidate_world_T_cam, scene.pose_grid.world_T_cam(candidates))
    assert np.array_equal(candidates, scene.neighbours(observation.pose_index))


def test_random_walk_is_seeded_and_prefers_unvisited(scene):
    config = small_config(steps=12)
    points = ground_truth_points(scene, config, 0)
    start = int(scene.start_poses[0])
    first = run_trajectory(scene, RandomWalk(), points, start, config, seed=7)
    again = run_trajectory(scene, RandomWalk(), points, start, config, seed=7)
    other = run_trajectory(scene, RandomWalk(), points, start, config, seed=8)
    assert np.array_equal(first.pose_indices, again.pose_indices)
    assert not np.array_equal(first.pose_indices, other.pose_indices)
    # with ~10+ neighbours per pose, preferring unvisited ones never revisits in 12 steps
    assert len(set(first.pose_indices.tolist())) == len(first.pose_indices)


def test_oracle_takes_the_candidate_with_the_largest_true_gain(scene):
    config = small_config(steps=1)
    points = ground_truth_points(scene, config, 0)
    start = int(scene.start_poses[0])
    trajectory = run_trajectory(scene, GreedyOracle(), points, start, config, seed=0)
    lengths = CoverageLengths.from_config(config.coverage, scene.box.diagonal)
    start_frame = scene.render_pose(start)
    finals = []
    for candidate in scene.neighbours(start):
        frame = scene.render_pose(int(candidate))
        finals.append(coverage_curve(points.points, [start_frame.depth, frame.depth],
                                     [start_frame.world_T_cam, frame.world_T_cam],
                                     scene.K, lengths, "visibility", points.outward)[-1])
    assert trajectory.coverage[-1] == pytest.approx(max(finals))


def test_every_policy_gets_the_same_starts_and_oracle_beats_random(scene):
    config = small_config(steps=10, n_starts=3)
    trajectories = evaluate([scene], config)
    by_policy = {}
    for t in trajectories:
        by_policy.setdefault(t.policy, []).append(t)
    starts = {name: [t.start_pose for t in runs] for name, runs in by_policy.items()}
    assert starts["random"] == starts["volumetric"] == starts["oracle"]
    assert starts["random"] == scene.start_poses[:3].tolist()
    for runs in by_policy.values():  # same start frame, same first coverage
        assert [t.coverage[0] for t in runs] == [t.coverage[0] for t in by_policy["random"]]
    mean = {name: np.mean([t.auc for t in runs]) for name, runs in by_policy.items()}
    assert mean["oracle"] > mean["random"]
    assert mean["volumetric"] > mean["random"]
