"""Device keys and what the actors ask Ray for, checked before Ray starts: `cuda` on a machine
whose torch sees no GPU exits with status 2 naming the key; the GPU shares and custom resources
of the actors (macarons_launch.devices, SystemPlan)."""

import subprocess
import sys

import pytest
import torch

from macarons_config.errors import ConfigError
from macarons_launch.config import plain_config
from macarons_launch.devices import gpu_share, placement, resources
from macarons_launch.plan import plan_of
from macarons_launch.tasks import EXIT_BAD_CONFIG, dispatch

from system_config import ROOT, compose_config


@pytest.fixture
def no_gpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 0)


@pytest.mark.parametrize("override, key", [("explorer.device=cuda", "explorer.device"),
                                            ("learner.device=cuda:1", "learner.device"),
                                            ("explorer.device=gpu", "explorer.device"),
                                            ("ray.learner_gpus=-1", "ray.learner_gpus"),
                                            ("ray.explorer_gpus=1.5", "ray.explorer_gpus"),
                                            ("ray.explorer_resources={CPU: 1}", "ray.explorer_resources.CPU")])
def test_bad_devices_exit_2_before_ray(tmp_path, capsys, no_gpu, override, key):
    import ray

    cfg = compose_config("preset=tiny", f"run_dir={tmp_path}", override)
    assert dispatch(cfg) == EXIT_BAD_CONFIG
    err = capsys.readouterr().err
    assert f"'{key}'" in err
    if "cuda" in override:
        assert "torch.cuda.is_available() is False" in err
    assert not ray.is_initialized()
    assert not (tmp_path / "memory.zarr").exists()


def test_evaluation_planners_on_cuda_without_a_gpu_exit_2(tmp_path, capsys, no_gpu):
    cfg = compose_config("preset=tiny", "task=evaluate", "policy=macarons_untrained", "explorer.device=cuda",
                         f"run_dir={tmp_path}", "workers=1")
    assert dispatch(cfg) == EXIT_BAD_CONFIG
    assert "'explorer.device'" in capsys.readouterr().err


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU: cuda is valid here")
def test_launch_py_with_cuda_exits_2(tmp_path):
    run = subprocess.run([sys.executable, "launch.py", "preset=tiny", "learner.device=cuda", f"run_dir={tmp_path}"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == EXIT_BAD_CONFIG
    assert "config key 'learner.device'" in run.stderr
    assert not (tmp_path / "memory.zarr").exists()


@pytest.mark.parametrize("device, given, actors, gpus, share", [
    ("cpu", None, 5, 4, 0.0), ("auto", None, 5, 0, 0.0), ("auto", None, 5, 1, 0.2), ("cuda", None, 5, 1, 0.2),
    ("cuda", None, 5, 4, 0.5), ("cuda:0", None, 3, 8, 1.0), ("cuda", None, 9, 4, 1 / 3),
    ("cpu", 0.25, 5, 0, 0.25), ("cuda", 2, 1, 8, 2.0), ("cuda", 0, 5, 1, 0.0)])
def test_gpu_shares(device, given, actors, gpus, share):
    got = gpu_share(device, given, actors, gpus, "ray.explorer_gpus")
    assert got == pytest.approx(share)
    if given is None and gpus:
        # An automatic share packs every actor onto the GPUs (Ray cannot split one actor's fraction).
        per_gpu = int(1 / got + 1e-9) if got else 0
        assert got == 0 or per_gpu * gpus >= actors


def test_resources_are_checked():
    assert resources(None, "ray.explorer_resources") == {}
    assert resources({"explorer_node": 1}, "ray.explorer_resources") == {"explorer_node": 1.0}
    for bad, key in (({"explorer_node": 0}, "ray.explorer_resources.explorer_node"),
                     ({"GPU": 1}, "ray.explorer_resources.GPU"), ([1], "ray.explorer_resources")):
        with pytest.raises(ConfigError) as error:
            resources(bad, "ray.explorer_resources")
        assert error.value.key == key


def test_a_joined_cluster_may_ask_for_gpus_the_driver_lacks(no_gpu):
    section = {"explorer_gpus": 0.5, "explorer_resources": {"explorer_node": 1}}
    assert placement("explorer", "cuda", section, 3, joined=True) == {"num_gpus": 0.5,
                                                                      "resources": {"explorer_node": 1.0}}
    with pytest.raises(ConfigError, match="ray.explorer_gpus"):
        placement("explorer", "cuda", section, 3, joined=False)         # local: this machine must have one
    with pytest.raises(ConfigError):
        placement("explorer", "cuda", {}, 3, joined=True)               # no explicit share: checked here


def test_the_plan_carries_the_actors_requests(tmp_path, no_gpu):
    plain = plain_config(compose_config("preset=tiny", "workers=3", "explorer.device=cpu",
                                        "ray.explorer_resources={explorer_node: 1}", "ray.learner_gpus=0.5",
                                        f"run_dir={tmp_path}"))
    plan = plan_of(plain, tmp_path, False, "train")
    assert plan.explorer_placement == {"num_gpus": 0.0, "resources": {"explorer_node": 1.0}}
    assert plan.learner_placement == {"num_gpus": 0.5, "resources": {}}
    assert plan.explorer.explorer.device == "cpu" and plan.learner.config.device == "auto"
    replay = plan_of(plain, tmp_path, False, "replay")
    assert replay.explorer_placement == {}


def test_a_resume_may_move_the_networks_to_another_device(tmp_path):
    from omegaconf import OmegaConf

    from system_config import make_run, run_command

    from macarons_launch.run_folder import resolved_config
    from system_config import compose_config

    run = make_run(tmp_path / "run")
    assert OmegaConf.load(run / "config.yaml").explorer.device == "auto"
    line = (f"resume={run}", "budget.trajectories=1", "explorer.device=cpu", "learner.device=cpu")
    saved, _, _ = resolved_config(compose_config(*line), list(line))
    assert saved["explorer"]["device"] == "cpu" and saved["learner"]["device"] == "cpu"
    assert saved["explorer"]["steps"] == 3                             # the run's own keys stay
    assert run_command(*line) == 0                 # accepted (its budget is spent: it stops at once)
    assert run_command(f"resume={run}", "budget.trajectories=1", "explorer.steps=4") == EXIT_BAD_CONFIG
