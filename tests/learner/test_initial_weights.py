"""learner.initial_weights: a run's networks start from a weights file (no cube initialisation),
a missing or unfitting file is refused naming the key, and the checkpoint and exported weights
say where the run started from."""

from dataclasses import replace

import pytest
import torch

from macarons_config.errors import ConfigError
from macarons_launch.plan import checked_initial_weights
from learner.config import LearnerConfig
from learner.learner import Learner
from learner.replay import replay_settings
from learner.service import LearnerService, LearnerSpec
from memory_store.config import MemoryConfig
from scenes.config import CameraConfig
from models.networks import Networks
from models.weights_file import half_parameters, write_weights
from pathlib import Path

SHIPPED_CPU = Path(__file__).resolve().parents[2] / "weights" / "macarons-cpu.pt"


def _weights_file(models, path, seed=5):
    nets = Networks.fresh(models, seed=seed)
    parameters = {name: {key for key, _ in getattr(nets, name).named_parameters()}
                  for name in ("depth", "occupancy", "coverage")}
    from dataclasses import asdict

    write_weights(path, half_parameters(nets.state_dicts(), parameters),
                  {"preset": "tiny", "models": asdict(models)}, 10_000_000)
    return Networks.load(path, models)


def _spec(tiny_memory, run_dir, **learner):
    plain = tiny_memory["plain"]
    config = replace(LearnerConfig.from_dict(plain["learner"], {"depth": 1, "occupancy": 1, "coverage": 1}),
                     **learner)
    settings = replay_settings(tiny_memory["explorer"], tiny_memory["models"],
                               CameraConfig.from_dict(plain["camera"]), config.augmentation)
    return LearnerSpec(config=config, settings=settings, memory=MemoryConfig.from_cfg(plain),
                       memory_url=tiny_memory["url"], run_dir=str(run_dir), seed=0, threads=1,
                       stop_when_caught_up=True)


def test_a_service_starts_from_the_file_without_the_cube_initialisation(tiny_memory, tmp_path, monkeypatch):
    models = tiny_memory["models"]
    expected = _weights_file(models, tmp_path / "start.pt")
    calls = []
    monkeypatch.setattr(Learner, "initialise", lambda self: calls.append(1) or [])
    service = LearnerService(_spec(tiny_memory, tmp_path / "run", initial_weights=str(tmp_path / "start.pt")))
    assert calls == []                                         # no cube initialisation over the file
    fresh = Networks.fresh(models, seed=0)
    for name in ("depth", "occupancy", "coverage"):
        got = getattr(service.learner.networks, name).state_dict()
        want = getattr(expected, name).state_dict()
        assert all(torch.equal(got[key], want[key]) for key in want)
        # The file's weights, not the learner's own fresh seed-0 ones.
        assert any(not torch.equal(got[key], value) for key, value in getattr(fresh, name).state_dict().items()
                   if value.is_floating_point())
    assert service.learner.initialised
    state = torch.load(tmp_path / "run" / "checkpoints" / "latest.pt", weights_only=True)
    assert state["started_from"] == str(tmp_path / "start.pt")
    service.metrics.close()


def test_without_initial_weights_the_cube_initialisation_runs(tiny_memory, tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(Learner, "initialise", lambda self: calls.append(1) or [])
    service = LearnerService(_spec(tiny_memory, tmp_path / "run"))
    assert calls == [1] and service.learner.started_from is None
    service.metrics.close()


def test_a_missing_or_unfitting_file_is_refused_naming_the_key(tiny_memory, tmp_path):
    models = tiny_memory["models"]
    with pytest.raises(ConfigError, match=r"learner.initial_weights.*no weights file at 'nowhere.pt'"):
        checked_initial_weights("nowhere.pt", models, "tiny")
    # The shipped cpu file under the tiny preset: its shapes differ.
    with pytest.raises(ConfigError, match=r"learner.initial_weights.*does not fit the configured preset 'tiny'"):
        checked_initial_weights(str(SHIPPED_CPU), models, "tiny")
    (tmp_path / "garbage.pt").write_bytes(b"not a torch file")
    with pytest.raises(ConfigError, match=r"learner.initial_weights.*cannot be read with weights_only=True"):
        checked_initial_weights(str(tmp_path / "garbage.pt"), models, "tiny")


def test_a_repository_relative_path_resolves_from_anywhere(compose_tiny, tmp_path, monkeypatch):
    from models.config import ModelsConfig

    monkeypatch.chdir(tmp_path)
    cpu = ModelsConfig.from_cfg(compose_tiny("preset=cpu"))
    assert checked_initial_weights("weights/macarons-cpu.pt", cpu, "cpu") == SHIPPED_CPU.resolve()


def test_the_key_must_be_a_path_or_null():
    with pytest.raises(ConfigError, match="learner.initial_weights"):
        LearnerConfig.from_dict({"initial_weights": 3})
    assert LearnerConfig.from_dict({"initial_weights": None}).initial_weights is None


def test_a_fine_tune_may_change_the_loss_but_not_what_the_networks_compute(compose_tiny):
    from models.config import ModelsConfig

    loss = ModelsConfig.from_cfg(compose_tiny("preset=cpu", "models.depth.hint_window=5",
                                              "models.depth.ssim_weight=0.5", "models.depth.automask=false"))
    assert checked_initial_weights(str(SHIPPED_CPU), loss, "cpu") == SHIPPED_CPU.resolve()
    planes = ModelsConfig.from_cfg(compose_tiny("preset=cpu", "models.depth.plane_spacing=inverse"))
    with pytest.raises(ConfigError, match=r"models.depth.plane_spacing: file 'log', configured 'inverse'"):
        checked_initial_weights(str(SHIPPED_CPU), planes, "cpu")
