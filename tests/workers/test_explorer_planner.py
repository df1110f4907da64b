"""The MACARONS planner in the evaluation runner, and its selection in task=evaluate."""

import json
import subprocess
import sys

import numpy as np
import pytest

from macarons_config.errors import ConfigError
from evaluation.config import EvaluationConfig
from evaluation.runner import ground_truth_points, run_trajectory
from workers.planner import MacaronsPlanner, PlannerSettings, make_planner
from models.networks import Networks

from explorer_fixtures import ROOT, castle, explorer_config, models_config, tiny_preset


def evaluation_config(policy, **extra):
    section = dict(tiny_preset()["evaluation"], steps=4, **extra)
    return EvaluationConfig.from_dict(section, policy=policy, seed=0)


@pytest.mark.parametrize("perfect_depth", [False, True])
def test_planner_flies_an_evaluation_trajectory(perfect_depth):
    scene = castle()
    config = evaluation_config("random")
    models = models_config()
    planner = MacaronsPlanner(explorer_config(proxies=800), models, Networks.fresh(models, 0),
                              perfect_depth=perfect_depth, max_frames=1 + 4 * 2)
    assert planner.uses_ground_truth == perfect_depth
    points = ground_truth_points(scene, config, 0)
    trajectory = run_trajectory(scene, planner, points, int(scene.start_poses[0]), config, seed=3)
    poses = trajectory.pose_indices
    assert len(poses) == 5 and len(set(poses.tolist())) == 5          # unvisited first
    for before, after in zip(poses[:-1], poses[1:]):
        assert after in scene.neighbours(int(before))
    assert np.all(np.diff(trajectory.coverage) >= 0)
    surface = planner.reconstruction.surface
    assert surface.count > 0
    if not perfect_depth:
        # The runner hid depth (NaN) from the RGB planner: every depth came from the network.
        assert planner.reconstruction.depth_source.reads_ground_truth is False


def test_perfect_depth_reconstructs_the_real_surface():
    scene = castle()
    config = evaluation_config("random")
    models = models_config()
    planner = MacaronsPlanner(explorer_config(proxies=800), models, Networks.fresh(models, 0),
                              perfect_depth=True, max_frames=9)
    run_trajectory(scene, planner, ground_truth_points(scene, config, 0), int(scene.start_poses[0]),
                   config, seed=3)
    recon = planner.reconstruction
    cloud = recon.surface.points[:recon.surface.count].astype(np.float64) * recon.scale
    from scipy.spatial import cKDTree
    reference = ground_truth_points(scene, evaluation_config("random", n_points=8000), 0)
    distance, _ = cKDTree(reference.points).query(cloud[scene.box.contains(cloud)])
    assert np.median(distance) < 0.02 * scene.box.diagonal


def test_learned_policies_are_registered_with_their_weights_key(tmp_path):
    import torch

    cfg = tiny_preset()
    path = tmp_path / "weights.pt"
    torch.save({"models": Networks.fresh(models_config(), 2).state_dicts()}, path)
    cfg["evaluation"] = dict(cfg["evaluation"], weights=str(path))
    cfg["policy"] = ["random", "macarons", "macarons_perfect_depth", "macarons_perfect_depth_untrained"]
    cfg["margin"] = {"schedule": "arctan"}
    config = EvaluationConfig.from_cfg(cfg, planners=PlannerSettings.from_cfg)
    assert isinstance(config.planner, PlannerSettings) and config.planner.weights == str(path)
    for name, perfect_depth in (("macarons_perfect_depth", True), ("macarons_perfect_depth_untrained", True),
                                ("macarons", False)):
        planner = make_planner(name, config)
        assert planner.name == name and planner.perfect_depth == perfect_depth
    json.dumps(config.as_dict())
    with pytest.raises(ConfigError, match="evaluation.weights"):
        EvaluationConfig.from_dict(dict(cfg["evaluation"], weights=3), policy="macarons")


def test_weights_file_round_trip_and_bad_file(tmp_path):
    import torch

    models = models_config()
    nets = Networks.fresh(models, 4)
    path = tmp_path / "weights.pt"
    torch.save({"models": nets.state_dicts(), "version": 3}, path)
    loaded = Networks.load(path, models)
    for name, tensor in nets.state_dicts()["coverage"].items():
        assert torch.equal(tensor, loaded.coverage.state_dict()[name])
    torch.save({"depth": {}}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="occupancy"):
        Networks.load(tmp_path / "bad.pt", models)
    with pytest.raises(FileNotFoundError):
        Networks.load(tmp_path / "missing.pt", models)


def test_task_evaluate_runs_the_learned_planners(tmp_path):
    # The untrained controls: no weights file needed (the trained variants: tests/evaluation).
    command = [sys.executable, str(ROOT / "launch.py"), "task=evaluate", "preset=tiny",
               "policy=[random,macarons_untrained,macarons_perfect_depth_untrained]", "evaluation.steps=3",
               "evaluation.n_starts=1", "explorer.proxies=500", "scene.procedural=[{family: castle, seed: 0}]",
               f"run_dir={tmp_path}"]
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "freshly initialised networks (seed 0)" in done.stdout
    results = json.loads((tmp_path / "results.json").read_text())
    text = json.dumps(results)
    assert '"macarons_perfect_depth_untrained"' in text and '"macarons_untrained"' in text
