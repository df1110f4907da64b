"""Device keys (learner.device, explorer.device): their syntax, what they resolve to, and weights
as they travel between processes (CPU copies)."""

from collections import OrderedDict

import pytest
import torch

from learner.config import LearnerConfig
from macarons_config.devices import cuda_index, parse_device
from macarons_config.errors import ConfigError
from models.device import as_numpy, module_device, resolve_device, to_cpu
from workers.config import ExplorerConfig


@pytest.mark.parametrize("given, parsed", [(None, "auto"), ("auto", "auto"), ("cpu", "cpu"), ("cuda", "cuda"),
                                           ("cuda:0", "cuda:0"), ("cuda:12", "cuda:12"), (" CUDA:3 ", "cuda:3"),
                                           ("CPU", "cpu")])
def test_device_keys_parse(given, parsed):
    assert parse_device(given, "explorer.device") == parsed


@pytest.mark.parametrize("given", ["gpu", "cuda:", "cuda:-1", "cuda:01", "cpu:0", "cuda:1.5", "", 0, True, ["cpu"]])
def test_bad_device_keys_name_the_key(given):
    with pytest.raises(ConfigError) as error:
        parse_device(given, "learner.device")
    assert error.value.key == "learner.device"
    assert "auto, cpu, cuda, cuda:N" in str(error.value)


@pytest.mark.parametrize("device, index", [("cpu", None), ("auto", None), ("cuda", 0), ("cuda:0", 0), ("cuda:7", 7)])
def test_cuda_index(device, index):
    assert cuda_index(device) == index


def test_room_configs_read_the_device_keys():
    assert ExplorerConfig.from_dict({}).device == "auto"
    assert ExplorerConfig.from_dict({"device": "cuda:1"}).device == "cuda:1"
    assert LearnerConfig.from_dict({"device": "cpu"}).device == "cpu"
    assert LearnerConfig.from_dict({}).device == "auto"
    for make, key in ((lambda: ExplorerConfig.from_dict({"device": "tpu"}), "explorer.device"),
                      (lambda: LearnerConfig.from_dict({"device": "cuda:x"}), "learner.device")):
        with pytest.raises(ConfigError) as error:
            make()
        assert error.value.key == key


def test_auto_follows_what_torch_sees(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    assert resolve_device("cpu") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("auto") == torch.device("cuda")
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(RuntimeError, match="sees 2 CUDA GPU"):
        resolve_device("cuda:2")


def test_cuda_without_a_gpu_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for device in ("cuda", "cuda:0"):
        with pytest.raises(RuntimeError, match="sees no CUDA GPU"):
            resolve_device(device)


def test_to_cpu_copies_tensors_and_keeps_state_dict_metadata():
    module = torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(2))
    state = module.state_dict()
    copied = to_cpu({"model": state, "step": [torch.tensor(3.0), ("betas", 0.9)], "lr": 1e-3})
    assert isinstance(copied["model"], OrderedDict)
    assert copied["model"]._metadata == state._metadata
    assert copied["step"][1] == ("betas", 0.9) and copied["lr"] == 1e-3
    for key, tensor in state.items():
        assert copied["model"][key].device.type == "cpu"
        assert torch.equal(copied["model"][key], tensor)
        if tensor.numel():
            assert copied["model"][key].data_ptr() != tensor.data_ptr()      # a copy, not a view
    with torch.no_grad():
        module[0].weight.add_(1.0)
    assert not torch.equal(copied["model"]["0.weight"], module[0].weight)
    fresh = torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(2))
    fresh.load_state_dict(copied["model"])
    assert torch.equal(fresh[0].bias, module[0].bias)


def test_module_device_and_as_numpy():
    assert module_device(torch.nn.Linear(2, 2)) == torch.device("cpu")
    assert module_device(torch.nn.ReLU()) == torch.device("cpu")
    assert as_numpy(torch.tensor([1.5, 2.0])).tolist() == [1.5, 2.0]
    assert as_numpy([1, 2]) == [1, 2]
