"""learner.export_weights: a learner checkpoint becomes the fp16 weights file that ships, which
loads back with weights_only=True into the configured networks (models/weights_file.py)."""

import pickle

import pytest
import torch
from omegaconf import OmegaConf

from learner.config import LearnerConfig
from learner.export_weights import ExportError, export, main
from learner.learner import Learner
from learner.replay import replay_settings
from models.config import ModelsConfig
from scenes.config import ScenesConfig
from workers.config import ExplorerConfig
from models.networks import Networks
from models.weights_file import FORMAT, WeightsFileError, half_parameters, read_weights


def make_run(folder, plain, seed=3):
    """A run folder as training leaves it: config.yaml and checkpoints/latest.pt of a real
    Learner whose weights were moved away from their initial values."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(plain)))
    models = ModelsConfig.from_cfg(plain)
    settings = replay_settings(ExplorerConfig.from_cfg(plain), models, ScenesConfig.from_cfg(plain).camera, None)
    learner = Learner(LearnerConfig.from_cfg(plain), settings, None, seed=seed,
                      checkpoint_dir=folder / "checkpoints")
    with torch.no_grad():
        generator = torch.Generator().manual_seed(seed)
        for name in ("depth", "occupancy", "coverage"):
            for parameter in getattr(learner.networks, name).parameters():
                parameter.add_(0.01 * torch.randn(parameter.shape, generator=generator))
    learner.updates = {"depth": 7, "occupancy": 5, "coverage": 4}
    return learner.save(), learner, models


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, compose_tiny):
    plain = compose_tiny()
    checkpoint, learner, models = make_run(tmp_path_factory.mktemp("run"), plain)
    return checkpoint, learner, models, plain


def test_fp16_round_trip_loads_with_weights_only(tiny_run, tmp_path):
    checkpoint, learner, models, _ = tiny_run
    output = tmp_path / "weights" / "macarons-tiny.pt"
    done = export(checkpoint, output)
    raw = torch.load(output, map_location="cpu", weights_only=True)
    assert raw["format"] == FORMAT and set(raw) == {"format", "metadata", "models"}
    meta = raw["metadata"]
    assert meta["preset"] == "tiny" and meta["track"] == "rgb"
    # Nothing names a folder of this machine: the run by its folder's name, the checkpoint by its own.
    assert str(checkpoint.parent.parent) not in repr(meta) and str(tmp_path) not in repr(meta)
    assert meta["trained"]["run_id"] == checkpoint.parent.parent.name and meta["trained"]["checkpoint"] == "latest.pt"
    assert meta["trained"]["updates"] == {"depth": 7, "occupancy": 5, "coverage": 4}
    assert meta["models"]["depth"]["num_planes"] == models.depth.num_planes
    loaded = Networks.load(output, models, "tiny")
    assert loaded.metadata == meta
    count = 0
    for name in ("depth", "occupancy", "coverage"):
        module = getattr(learner.networks, name)
        stored = raw["models"][name]
        mine = getattr(loaded, name).state_dict()
        for key, parameter in module.named_parameters():
            assert stored[key].dtype == torch.float16
            # fp32 again after loading, and exactly the fp16 rounding of the trained value.
            assert mine[key].dtype == torch.float32
            assert torch.equal(mine[key], parameter.detach().half().float())
            assert torch.allclose(mine[key], parameter.detach(), rtol=2 ** -10, atol=1e-7)
            count += parameter.numel()
        for key, buffer in module.named_buffers():
            if key in stored and buffer.is_floating_point():
                assert stored[key].dtype == buffer.dtype and torch.equal(stored[key], buffer)
    assert done["parameters"] == count
    # fp16 parameters: about 2 bytes each, plus the container and buffers.
    assert 2 * count < done["bytes"] < 2 * count + 200_000 and done["bytes"] == output.stat().st_size


def test_size_limit_writes_nothing(tiny_run, tmp_path):
    checkpoint = tiny_run[0]
    output = tmp_path / "too-big.pt"
    with pytest.raises(ExportError, match=r"over the 0\.10 MB limit") as error:
        export(checkpoint, output, max_bytes=100_000)
    assert str(output) in str(error.value)
    assert not output.exists() and not list(tmp_path.iterdir())


def test_command_line_reports_and_refuses(tiny_run, tmp_path, capsys):
    checkpoint = tiny_run[0]
    output = tmp_path / "w.pt"
    assert main([str(checkpoint), str(output)]) == 0
    said = capsys.readouterr().out
    assert "MB" in said and "fp16" in said and "'tiny'" in said
    assert main([str(checkpoint), str(tmp_path / "x.pt"), "--max-mb", "0.01"]) == 2
    assert "limit" in capsys.readouterr().err
    assert main([str(tmp_path / "missing.pt"), str(tmp_path / "y.pt")]) == 2
    assert "missing.pt" in capsys.readouterr().err


def test_checkpoint_of_another_preset_is_refused(tiny_run, tmp_path, compose_tiny):
    checkpoint = tiny_run[0]
    other = compose_tiny("models.occupancy.head_width=48")
    (tmp_path / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(other)))
    with pytest.raises(ExportError, match="does not fit") as error:
        export(checkpoint, tmp_path / "w.pt", config_path=tmp_path / "config.yaml")
    assert "occupancy." in str(error.value) and "shape" in str(error.value)
    assert not (tmp_path / "w.pt").exists()


def test_run_config_is_needed(tmp_path, tiny_run):
    import shutil

    lone = tmp_path / "lone" / "checkpoints"
    lone.mkdir(parents=True)
    shutil.copy(tiny_run[0], lone / "latest.pt")
    with pytest.raises(ExportError, match="--run-config"):
        export(lone / "latest.pt", tmp_path / "w.pt")


def test_fp16_overflow_is_refused():
    state = {name: {"w": torch.tensor([1.0, 1e6])} for name in ("depth", "occupancy", "coverage")}
    with pytest.raises(WeightsFileError, match="fp16 range"):
        half_parameters(state, {name: {"w"} for name in state})


class Payload:
    """Anything that is not a tensor or plain data: weights_only refuses to unpickle it."""


def test_files_that_need_code_to_load_are_refused(tmp_path):
    path = tmp_path / "code.pt"
    with open(path, "wb") as handle:
        torch.save({"models": {"depth": {}, "occupancy": {}, "coverage": {}}, "extra": Payload()}, handle,
                   pickle_module=pickle)
    with pytest.raises(WeightsFileError, match="weights_only=True") as error:
        read_weights(path)
    assert str(path) in str(error.value)
