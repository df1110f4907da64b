"""Every planner decides ties and all-zero scores the same way: unvisited candidates first,
then the best score, then a seeded draw (evaluation.policy.best_with_ties; the learned
planner's workers.reconstruction.unvisited_first + choose_best)."""

from pathlib import Path

import numpy as np
import pytest

from evaluation.baselines import VolumetricInformationGain
from evaluation.policy import best_with_ties
from evaluation.runner import ground_truth_points, run_trajectory
from tests.evaluation.scenes_for_tests import blocks_scene, small_config
from workers.reconstruction import choose_best, unvisited_first


def test_all_zero_scores_never_revisit_while_an_unvisited_candidate_exists():
    candidates = np.arange(10, 20)
    visited = (10, 11, 12, 13, 14, 15, 16)
    rng = np.random.default_rng(0)
    chosen = {best_with_ties(candidates, np.zeros(10), visited, rng) for _ in range(500)}
    assert chosen == {17, 18, 19}                       # every unvisited one, never a visited one
    everything = tuple(range(10, 20))
    assert {best_with_ties(candidates, np.zeros(10), everything, rng) for _ in range(500)} == set(range(10, 20))


def test_a_visited_candidate_with_the_best_score_loses_to_an_unvisited_one():
    candidates = np.array([3, 4, 5, 6])
    scores = np.array([9.0, 1.0, 2.0, 2.0])             # the visited pose 3 scores best
    rng = np.random.default_rng(1)
    picks = [best_with_ties(candidates, scores, (3,), rng) for _ in range(200)]
    assert set(picks) == {5, 6}                         # the best of the unvisited, ties drawn
    with pytest.raises(ValueError, match="4 candidates for 3 scores"):
        best_with_ties(candidates, scores[:3], (), rng)


def test_the_learned_planner_decides_by_the_same_rule():
    generator = np.random.default_rng(5)
    for _ in range(300):
        candidates = np.unique(generator.integers(0, 40, size=generator.integers(2, 12)))
        visited = tuple(generator.choice(np.arange(40), size=generator.integers(0, 30), replace=False).tolist())
        scores = np.where(generator.random(len(candidates)) < 0.5, 0.0, generator.integers(0, 3, len(candidates)))
        seed = int(generator.integers(1 << 30))
        pool = unvisited_first(candidates, visited)
        learned = choose_best(pool, scores[np.isin(candidates, pool)], np.random.default_rng(seed))
        assert learned == best_with_ties(candidates, scores, visited, np.random.default_rng(seed))


def test_volumetric_keeps_moving_once_nothing_unknown_is_left_in_view(tmp_path):
    """Once the voxels in view are known every score is 0: the volumetric planner flies on to
    new poses (a random walk among the unvisited) instead of bouncing between two."""
    scene = blocks_scene(tmp_path)
    config = small_config(steps=30, voxel_cells=8, policy=["volumetric"])
    points = ground_truth_points(scene, config, 0)
    policy = VolumetricInformationGain(8, 4, 1.0)
    trajectory = run_trajectory(scene, policy, points, int(scene.start_poses[0]), config, seed=0)
    poses = trajectory.pose_indices.tolist()
    assert len(set(poses)) == len(poses) == 31


@pytest.mark.parametrize("scene_number", range(8))
def test_baselines_fly_at_least_90_distinct_poses_on_every_shared_monument(scene_number):
    """The symptom the rule fixed, on real data: every shared monument (tiny preset's sizes, its
    first start), 100 steps; every baseline visits at least 90 distinct poses of the 101 (the
    unvisited candidates remain many: a monument's grid has hundreds of poses)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from evaluation.baselines import make_policy
    from evaluation.config import EvaluationConfig
    from evaluation.runner import trajectory_seed
    from scenes.config import ScenesConfig
    from scenes.scene import build_scene, scene_mesh_for

    root = Path(__file__).resolve().parents[2]
    with initialize_config_dir(config_dir=str(root / "conf"), version_base=None):
        cfg = compose("config", overrides=["preset=tiny", "scene=monuments", "task=evaluate",
                                           "policy=[random,volumetric,oracle]", "evaluation.steps=100",
                                           "evaluation.progress=false"])
    plain = OmegaConf.to_container(cfg, resolve=True)
    config = EvaluationConfig.from_dict(plain["evaluation"], policy=plain["policy"], seed=plain["seed"])
    scenes = ScenesConfig.from_cfg(plain)
    chosen = scenes.scenes[scene_number]
    scene = build_scene(scene_mesh_for(chosen), chosen, scenes.camera, chosen.name)
    assert int(scene.pose_grid.valid.sum()) > 200
    points = ground_truth_points(scene, config, scene_number)
    distinct = {}
    for policy in config.policies:
        trajectory = run_trajectory(scene, make_policy(policy, config), points, int(scene.start_poses[0]), config,
                                    seed=trajectory_seed(plain["seed"], scene_number, 0))
        assert len(trajectory.pose_indices) == 101
        distinct[policy] = len(set(trajectory.pose_indices.tolist()))
    assert min(distinct.values()) >= 90, (chosen.name, distinct)
