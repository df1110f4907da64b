"""The learned policies of task=evaluate: trained weights (given, or the file that ships with the
repository), their untrained controls, and what the outputs say about both."""

import json
import subprocess
import sys
from dataclasses import asdict

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from macarons_config.errors import ConfigError
from evaluation.config import EvaluationConfig
from evaluation.learned_weights import REPOSITORY, announcements, learning_gains, weights_path
from evaluation.reports import write_reports
from evaluation.runner import Trajectory
from models.config import ModelsConfig
from models.networks import Networks
from workers.planner import PlannerSettings, make_planner

from weights_for_tests import ROOT, preset, stage_record, write_weights_file

SCENE = "scene.procedural=[{family:castle,seed:0}]"


def launched_config(plain):
    """EvaluationConfig.from_cfg as launch.py calls it: with the learned planners' reader."""
    return EvaluationConfig.from_cfg(plain, planners=PlannerSettings.from_cfg)


def composed(*overrides, preset_name="tiny"):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        cfg = compose("config", overrides=[f"preset={preset_name}", "task=evaluate", *overrides])
    return OmegaConf.to_container(cfg, resolve=True)


@pytest.fixture(scope="module")
def tiny_models():
    return ModelsConfig.from_dict(preset("tiny")["models"])


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory, tiny_models):
    path = tmp_path_factory.mktemp("weights") / "macarons-tiny.pt"
    nets = write_weights_file(path, tiny_models)
    return path, nets


def test_the_shipped_file_is_repository_relative_per_preset(tmp_path, monkeypatch):
    plain = composed(preset_name="cpu")
    assert plain["evaluation"]["weights"] is None
    assert plain["evaluation"]["shipped_weights"] == "weights/macarons-cpu.pt"
    monkeypatch.chdir(tmp_path)             # not the working directory: the repository
    path, origin = weights_path(None, plain["evaluation"]["shipped_weights"])
    assert path == ROOT / "weights" / "macarons-cpu.pt" == REPOSITORY / "weights/macarons-cpu.pt"
    assert origin == "shipped"
    given, origin = weights_path("run/latest.pt", plain["evaluation"]["shipped_weights"])
    assert given == tmp_path / "run" / "latest.pt" and origin == "evaluation.weights"


def test_untrained_controls_fly_fresh_seeded_networks_and_need_no_file(tmp_path, tiny_models):
    plain = composed("policy=[macarons_untrained,macarons_perfect_depth_untrained]", "seed=5",
                     f"evaluation.shipped_weights={tmp_path / 'absent.pt'}")
    config = launched_config(plain)
    assert config.weights_used is None and config.planner.weights is None
    expected = Networks.fresh(tiny_models, 5).state_dicts()
    for name, perfect in (("macarons_untrained", False), ("macarons_perfect_depth_untrained", True)):
        planner = make_planner(name, config)
        assert planner.name == name and planner.perfect_depth == perfect
        assert planner.uses_ground_truth == perfect
        for network, state in planner.networks.state_dicts().items():
            for key, tensor in state.items():
                assert torch.equal(tensor, expected[network][key])
    assert announcements(config) == [
        "macarons_untrained: untrained control, freshly initialised networks (seed 5)",
        "macarons_perfect_depth_untrained: untrained control, freshly initialised networks (seed 5)"]


def test_trained_policies_use_the_shipped_weights_when_none_are_given(tiny_weights):
    path, nets = tiny_weights
    config = launched_config(composed("policy=[macarons,macarons_untrained]", "seed=0",
                                                f"evaluation.shipped_weights={path}"))
    assert config.weights_used.origin == "shipped" and config.weights_used.path == str(path)
    assert config.planner.weights == str(path)
    trained, untrained = make_planner("macarons", config), make_planner("macarons_untrained", config)
    for key, tensor in nets.occupancy.state_dict().items():
        assert torch.equal(trained.networks.occupancy.state_dict()[key], tensor.half().float())
    # The control is not the trained file: fresh seed 0, while the file holds seed 5.
    assert not torch.equal(next(untrained.networks.coverage.parameters()),
                           next(trained.networks.coverage.parameters()))
    lines = announcements(config)
    assert lines[0].startswith(f"macarons: evaluation.weights not given, using the shipped weights {path}")
    assert "preset 'tiny'" in lines[0]
    record = config.as_dict()["weights_used"]
    assert record["origin"] == "shipped" and record["metadata"]["preset"] == "tiny"
    json.dumps(config.as_dict())


def test_given_weights_win_and_a_missing_control_is_pointed_out(tmp_path, tiny_weights):
    path, _ = tiny_weights
    config = launched_config(composed("policy=[macarons_perfect_depth]", f"evaluation.weights={path}",
                                                f"evaluation.shipped_weights={tmp_path / 'absent.pt'}"))
    assert config.weights_used.origin == "evaluation.weights"
    lines = announcements(config)
    assert lines[0].startswith(f"macarons_perfect_depth: weights from evaluation.weights {path}")
    assert "macarons_perfect_depth_untrained is not evaluated" in lines[1]


def test_missing_shipped_weights_say_how_to_get_them(tmp_path):
    missing = tmp_path / "weights" / "macarons-tiny.pt"
    with pytest.raises(ConfigError) as error:
        launched_config(composed("policy=[random,macarons]", f"evaluation.shipped_weights={missing}"))
    message = str(error.value)
    assert error.value.key == "evaluation.weights"
    assert str(missing) in message and "python -m learner.export_weights" in message
    assert "python launch.py preset=tiny" in message and "macarons_untrained" in message
    with pytest.raises(ConfigError, match="does not exist") as error:
        launched_config(composed("policy=macarons", f"evaluation.weights={missing}"))
    assert error.value.key == "evaluation.weights"


def test_weights_of_another_preset_are_refused_with_what_differs(tmp_path):
    cpu_models = ModelsConfig.from_dict(preset("cpu")["models"])
    path = tmp_path / "macarons-cpu.pt"
    write_weights_file(path, cpu_models, preset_name="cpu")
    with pytest.raises(ConfigError) as error:
        launched_config(composed("policy=macarons", f"evaluation.weights={path}"))
    message = str(error.value)
    assert error.value.key == "evaluation.weights" and str(path) in message
    assert "trained for preset 'cpu'" in message and "the configured preset 'tiny'" in message
    tiny_width = preset("tiny")["models"]["depth"]["encoder_width"]
    assert f"models.depth.encoder_width: file 32, configured {tiny_width}" in message
    assert "shape [" in message and "configured" in message


def test_a_models_config_that_keeps_the_shapes_is_refused_too(tmp_path, tiny_models):
    # d_min changes the depth planes' meaning, not a single shape.
    other = asdict(tiny_models)
    other["depth"] = dict(other["depth"], d_min=other["depth"]["d_min"] * 2)
    path = tmp_path / "w.pt"
    write_weights_file(path, tiny_models, metadata_models=other)
    with pytest.raises(ConfigError, match=r"models\.depth\.d_min: file") as error:
        launched_config(composed("policy=macarons", f"evaluation.weights={path}"))
    assert "shape" not in str(error.value)


def test_evaluate_refuses_the_training_track():
    with pytest.raises(ConfigError, match="macarons_perfect_depth") as error:
        launched_config(composed("policy=random", "track=perfect_depth"))
    assert error.value.key == "track"
    with pytest.raises(ConfigError) as error:
        launched_config(composed("policy=random", "track=depthless"))
    assert error.value.key == "track"


def trajectory(scene, policy, start, coverage):
    curve = np.asarray(coverage, dtype=np.float64)
    n = len(curve)
    return Trajectory(scene_name=scene, policy=policy, start_number=start, start_pose=start, seed=0,
                      frame_world_T_cam=np.tile(np.eye(4), (n, 1, 1)), frame_is_pose=np.ones(n, bool),
                      frame_step=np.arange(n), pose_indices=np.arange(n), coverage=curve,
                      auc=float(curve.mean()), seconds=0.0)


def test_reports_show_what_learning_adds(tmp_path, tiny_weights):
    path, _ = tiny_weights
    config = launched_config(composed("policy=[random,macarons,macarons_untrained]",
                                                f"evaluation.shipped_weights={path}"))
    curves = {("a", "random"): [0.1, 0.2, 0.3], ("a", "macarons"): [0.2, 0.5, 0.8],
              ("a", "macarons_untrained"): [0.2, 0.4, 0.6], ("b", "random"): [0.0, 0.1, 0.2],
              ("b", "macarons"): [0.1, 0.2, 0.3], ("b", "macarons_untrained"): [0.0, 0.0, 0.3]}
    runs = [trajectory(scene, policy, 0, curve) for (scene, policy), curve in curves.items()]
    paths = write_reports(tmp_path, runs, config, {})
    results = json.loads(paths["results"].read_text())
    gain = results["learning_adds"]["macarons"]
    # Per scene: mean AUC trained minus untrained, computed from the curves by hand.
    assert gain["control"] == "macarons_untrained"
    assert gain["auc_gain_per_scene"] == pytest.approx({"a": 0.5 - 0.4, "b": 0.2 - 0.1})
    assert gain["auc_gain_mean_over_scenes"] == pytest.approx(0.1)
    learned = results["learned_policies"]
    assert learned["macarons"]["trained"] and learned["macarons"]["weights"] == str(path)
    assert learned["macarons"]["origin"] == "shipped" and learned["macarons"]["depth"] == "network"
    assert learned["macarons_untrained"] == {"trained": False, "weights": None, "origin": "fresh (seed 0)",
                                             "control_of": "macarons", "depth": "network"}
    assert "random" not in learned
    table = paths["table"].read_text()
    assert "| macarons | macarons_untrained |" in table
    assert "what learning adds to `macarons`: +0.100 AUC over `macarons_untrained` (mean over 2 scene(s))" in table
    assert learning_gains({"scenes": {"a": {"macarons": {"auc_mean": 1.0}}}}, ["macarons"]) == {}


def test_macarons_refuses_a_file_with_a_perfect_depth_stage_unless_asked(tmp_path, tiny_models):
    castle = {"source": "procedural", "name": "castle_0", "family": "castle", "seed": 0}
    path = tmp_path / "w.pt"
    write_weights_file(path, tiny_models, stages=[stage_record("rgb", [castle], ["depth"]),
                                                  stage_record("perfect_depth", [castle], ["occupancy", "coverage"])])
    with pytest.raises(ConfigError) as error:
        launched_config(composed("policy=[random,macarons]", f"evaluation.weights={path}"))
    message = str(error.value)
    assert error.value.key == "evaluation.weights" and str(path) in message
    assert "stage 2 of 2 (track 'perfect_depth', task train, networks occupancy+coverage" in message
    assert "evaluation.allow_perfect_depth_stages=true" in message
    # The perfect-depth policy flies it; `macarons` too when asked, with a warning naming the stage.
    assert launched_config(composed("policy=[macarons_perfect_depth]", f"evaluation.weights={path}"))
    config = launched_config(composed("policy=[macarons,macarons_perfect_depth]", f"evaluation.weights={path}",
                                      "evaluation.allow_perfect_depth_stages=true"))
    warnings = [line for line in announcements(config) if ": warning:" in line]
    assert len(warnings) == 1 and warnings[0].startswith("macarons: warning:")
    assert "stage 2 (track 'perfect_depth'" in warnings[0] and "stage 1" not in warnings[0]
    # Every stage on the RGB track: no refusal, no warning.
    write_weights_file(path, tiny_models, stages=[stage_record("rgb", [castle])])
    config = launched_config(composed("policy=[macarons]", f"evaluation.weights={path}"))
    assert not [line for line in announcements(config) if ": warning:" in line]
    assert [s["track"] for s in config.as_dict()["weights_used"]["metadata"]["stages"]] == ["rgb"]
    # A file from before the record reads as one stage of its metadata's track.
    write_weights_file(path, tiny_models, track="perfect_depth")
    with pytest.raises(ConfigError, match=r"stage 1 of 1 \(not recorded: .*track 'perfect_depth'"):
        launched_config(composed("policy=[macarons]", f"evaluation.weights={path}"))
    # A malformed record is refused naming the file and the stage.
    write_weights_file(path, tiny_models, stages=[stage_record("rgb"), dict(stage_record("rgb"), track="lidar")])
    with pytest.raises(ConfigError, match=r"w\.pt: stage 2 of 2: track 'lidar'"):
        launched_config(composed("policy=[macarons_perfect_depth]", f"evaluation.weights={path}"))


def test_the_old_procedural_perfect_depth_file_needs_the_override_for_macarons():
    from macarons_contracts.training_record import stages_of

    # The file of procedural scenes with perfect-depth occupancy and coverage, under its name
    # that says so once renamed.
    old = next(path for path in (ROOT / "weights" / "macarons-cpu-procedural-perfect-depth.pt",
                                 ROOT / "weights" / "macarons-cpu.pt") if path.is_file())
    metadata = Networks.load(old, ModelsConfig.from_dict(preset("cpu")["models"]), "cpu").metadata
    # Its record (written into its metadata from its documented recipe): depth on the RGB
    # track, then occupancy and coverage on the perfect-depth track.
    assert metadata["track"] == "perfect_depth"
    assert [(s.recorded, s.track, s.networks) for s in stages_of(metadata, str(old))] == [
        (True, "rgb", ("depth",)), (True, "perfect_depth", ("occupancy", "coverage"))]
    with pytest.raises(ConfigError, match="stage 2 of 2") as error:
        launched_config(composed("policy=[macarons]", f"evaluation.weights={old}", preset_name="cpu"))
    assert str(old) in str(error.value)
    config = launched_config(composed("policy=[macarons]", f"evaluation.weights={old}",
                                      "evaluation.allow_perfect_depth_stages=true", preset_name="cpu"))
    assert config.weights_used.path == str(old)


def test_task_evaluate_reports_trained_and_untrained_side_by_side(tmp_path, tiny_weights):
    path, _ = tiny_weights
    run_dir = tmp_path / "run"
    command = [sys.executable, "launch.py", "task=evaluate", "preset=tiny", SCENE,
               "policy=[macarons,macarons_untrained]", "evaluation.steps=3", "evaluation.n_starts=1",
               "explorer.proxies=500", f"evaluation.shipped_weights={path}", f"run_dir={run_dir}"]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"macarons: evaluation.weights not given, using the shipped weights {path}" in done.stdout
    assert "macarons_untrained: untrained control, freshly initialised networks (seed 0)" in done.stdout
    results = json.loads((run_dir / "results.json").read_text())
    scene = results["scenes"]["castle_0"]
    assert results["learning_adds"]["macarons"]["auc_gain_per_scene"]["castle_0"] == pytest.approx(
        scene["macarons"]["auc_mean"] - scene["macarons_untrained"]["auc_mean"])
    assert results["config"]["weights_used"]["path"] == str(path)
    assert "what learning adds to `macarons`" in done.stdout
    # A missing file stops the run before any scene is built, with the key named.
    missing = subprocess.run([*command[:-2], f"evaluation.shipped_weights={tmp_path / 'no.pt'}",
                              f"run_dir={tmp_path / 'other'}"], cwd=ROOT, capture_output=True, text=True,
                             timeout=120)
    assert missing.returncode == 2 and "evaluation.weights" in missing.stderr
    assert "learner.export_weights" in missing.stderr and not (tmp_path / "other").exists()
