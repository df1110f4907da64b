"""Training starts never meet an evaluation's: each training trajectory starts at a pose drawn
from its seed among the scene's valid poses with a valid neighbour, outside every evaluation
start pose of that scene, and the same seed gives the same start (a resume flies the same)."""

import numpy as np
import pytest

from scenes.config import CameraConfig, SceneConfig
from scenes.procedural import generate
from scenes.scene import build_scene
from scenes.settings import training_start_pose
from workers.service import scene_share, start_seed, trajectory_seed

CAMERA = CameraConfig(height=36, width=64, fov_deg=60.0, grid_poses=1500)


@pytest.fixture(scope="module")
def scenes():
    return [build_scene(generate(family, seed), SceneConfig.from_dict({"family": family, "seed": seed}), CAMERA)
            for family, seed in (("castle", 0), ("temple", 1), ("village", 2))]


def _training_starts(scenes, run_seed, workers, trajectories):
    """{(explorer, trajectory): (scene index, start pose)} exactly as ExplorerService.run draws them."""
    starts = {}
    for explorer in range(workers):
        share = scene_share(len(scenes), workers, explorer)
        for number in range(trajectories):
            index = share[number % len(share)]
            starts[explorer, number] = index, scenes[index].training_start(
                start_seed(trajectory_seed(run_seed, explorer, number)))
    return starts


def test_training_starts_are_disjoint_from_every_evaluation_start_and_valid(scenes):
    starts = _training_starts(scenes, run_seed=0, workers=2, trajectories=60)
    per_scene = {}
    for index, pose in starts.values():
        scene = scenes[index]
        assert pose not in set(scene.start_poses.tolist())
        assert scene.pose_grid.valid[pose] and len(scene.neighbours(pose)) > 0
        per_scene.setdefault(index, []).append(pose)
    assert sorted(per_scene) == [0, 1, 2]
    # Drawn, not one fixed pose: 40 trajectories of one scene start from many poses.
    assert all(len(set(poses)) > len(poses) // 2 for poses in per_scene.values())


def test_training_starts_are_reproducible_from_the_seed_and_move_with_it(scenes):
    first = _training_starts(scenes, run_seed=3, workers=2, trajectories=12)
    assert _training_starts(scenes, run_seed=3, workers=2, trajectories=12) == first
    other = _training_starts(scenes, run_seed=4, workers=2, trajectories=12)
    assert sum(first[k] != other[k] for k in first) > len(first) // 2


def test_the_draw_is_uniform_over_the_allowed_poses_and_refuses_when_none_is_left(scenes):
    scene = scenes[0]
    grid = scene.pose_grid
    allowed = np.array([p for p in np.setdiff1d(np.flatnonzero(grid.valid), scene.start_poses)
                        if len(grid.neighbours(int(p)))])
    rng = np.random.default_rng(0)
    draws = np.array([training_start_pose(grid, scene.start_poses, rng) for _ in range(40 * len(allowed))])
    assert set(draws.tolist()) <= set(allowed.tolist())
    counts = np.array([np.sum(draws == p) for p in allowed])
    # 40 expected draws per pose: every pose is drawn, none more than three times as often.
    assert counts.min() > 0 and counts.max() < 120
    with pytest.raises(ValueError, match="evaluation start poses"):
        training_start_pose(grid, np.flatnonzero(grid.valid), rng)
