"""The weights that ship (weights/macarons-cpu.pt, docs/weights.md) fit the cpu preset as it is
now: a change of a models-config value or shape in conf/preset/cpu.yaml would leave them refused
by task=evaluate, so it must come with retrained weights."""

from pathlib import Path

import torch
from omegaconf import OmegaConf

from models.config import ModelsConfig
from models.networks import Networks

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "weights" / "macarons-cpu.pt"


def test_the_shipped_weights_fit_the_cpu_preset_and_are_small_fp16_plain_data():
    assert SHIPPED.stat().st_size <= 10 * 1024 * 1024
    raw = torch.load(SHIPPED, map_location="cpu", weights_only=True)
    preset = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "preset" / "cpu.yaml"), resolve=True)
    networks = Networks.load(SHIPPED, ModelsConfig.from_dict(preset["models"]), "cpu")
    metadata = networks.metadata
    assert metadata["preset"] == "cpu" and metadata["track"] in ("rgb", "perfect_depth")
    if metadata["track"] == "perfect_depth":
        # That track does not train depth: the file's depth network came with the weights the
        # run started from (learner.initial_weights), which the metadata must name.
        assert metadata["trained"].get("started_from")
    fresh = Networks.fresh(ModelsConfig.from_dict(preset["models"]), 0)
    # Trained: every network's weights differ from the fresh ones.
    for name in ("depth", "occupancy", "coverage"):
        trained, initial = getattr(networks, name).state_dict(), getattr(fresh, name).state_dict()
        assert any(not torch.equal(trained[k], initial[k]) for k in trained if trained[k].is_floating_point()), name
    # Parameters are fp16; buffers (batch-norm statistics, a few thousand values) stay fp32.
    floats = [v for v in _tensors(raw) if v.is_floating_point()]
    half = sum(v.numel() for v in floats if v.dtype == torch.float16)
    assert half >= 0.99 * sum(v.numel() for v in floats)


def _tensors(value):
    if isinstance(value, torch.Tensor):
        yield value
    elif isinstance(value, dict):
        for item in value.values():
            yield from _tensors(item)
    elif isinstance(value, (list, tuple)):
        for item in value:
            yield from _tensors(item)


def test_another_preset_refuses_them_in_one_line_naming_the_file_and_what_differs():
    import pytest

    from models.weights_file import WeightsFileError

    tiny = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "preset" / "tiny.yaml"), resolve=True)
    with pytest.raises(WeightsFileError) as error:
        Networks.load(SHIPPED, ModelsConfig.from_dict(tiny["models"]), "tiny")
    message = str(error.value)
    assert "\n" not in message and str(SHIPPED) in message
    assert "'cpu'" in message and "'tiny'" in message and "shape" in message
