"""learner.device: published and checkpointed weights are CPU copies, device=cpu trains exactly as
the default does on this CPU machine, and a generator state saved on another kind of device
reseeds the generator deterministically."""

import numpy as np
import torch

from learner.config import LearnerConfig
from learner.learner import Learner
from learner.replay import replay_settings, sampling_kinds
from memory_store import MemorySampler, MemoryStore
from scenes.config import CameraConfig


def _learner(tiny_memory, device=None, seed=0, checkpoint_dir=None):
    plain = tiny_memory["plain"]
    section = {key: value for key, value in plain["learner"].items() if key != "device"}
    if device is not None:
        section["device"] = device
    config = LearnerConfig.from_dict(section, {"depth": 1, "occupancy": 1, "coverage": 1})
    settings = replay_settings(tiny_memory["explorer"], tiny_memory["models"], CameraConfig.from_dict(plain["camera"]),
                               config.augmentation)
    sampler = MemorySampler(MemoryStore.open(tiny_memory["url"], read_only=True), sampling_kinds(settings.sources),
                            seed=0, prefetch_depth=0)
    return Learner(config, settings, sampler, seed=seed, checkpoint_dir=checkpoint_dir)


def _train(learner, updates=6):
    return [learner.update(("depth", "occupancy", "coverage")[i % 3]).loss for i in range(updates)]


def _tensors(tree):
    if isinstance(tree, torch.Tensor):
        yield tree
    elif isinstance(tree, dict):
        for value in tree.values():
            yield from _tensors(value)
    elif isinstance(tree, (list, tuple)):
        for value in tree:
            yield from _tensors(value)


def test_published_weights_and_checkpoints_hold_cpu_copies(tiny_memory):
    learner = _learner(tiny_memory, "cpu")
    _train(learner, 3)
    weights = learner.weights()
    live = {name: dict(getattr(learner.networks, name).state_dict()) for name in weights}
    count = 0
    for name, state in weights.items():
        assert state.keys() == live[name].keys()
        for key, tensor in state.items():
            assert tensor.device.type == "cpu" and not tensor.requires_grad
            assert torch.equal(tensor, live[name][key])
            assert tensor.data_ptr() != live[name][key].data_ptr()        # a copy the training cannot change
            count += 1
    assert count > 50
    optimiser_tensors = list(_tensors(learner.state()["optimisers"]))
    assert len(optimiser_tensors) > 50 and all(t.device.type == "cpu" for t in optimiser_tensors)


def test_device_cpu_trains_as_the_default(tiny_memory):
    default, cpu = _learner(tiny_memory), _learner(tiny_memory, "cpu")
    assert default.config.device == "auto" and cpu.config.device == "cpu"
    assert default.device == cpu.device == torch.device("cpu")        # this machine has no GPU
    assert _train(default) == _train(cpu)
    for name, state in default.weights().items():
        other = cpu.weights()[name]
        assert all(torch.equal(state[key], other[key]) for key in state)
    assert torch.equal(default.generator.get_state(), cpu.generator.get_state())


def test_a_generator_state_from_another_device_reseeds(tiny_memory, tmp_path):
    learner = _learner(tiny_memory, "cpu", seed=5, checkpoint_dir=tmp_path)
    _train(learner, 3)
    state = learner.state()
    # A CUDA generator's state is 16 bytes (seed, offset); a CPU generator cannot take it.
    state["rng"]["generator"] = torch.zeros(16, dtype=torch.uint8)
    from learner.checkpoint import save_checkpoint

    path = save_checkpoint(state, tmp_path / "other_device.pt")
    twin = _learner(tiny_memory, "cpu", seed=5)
    twin.restore(path)
    expected = int(np.random.SeedSequence([5, 7, 3]).generate_state(1)[0])
    assert twin.total_updates == 3
    assert twin.generator.initial_seed() == expected
    assert torch.equal(torch.rand(4, generator=twin.generator),
                       torch.rand(4, generator=torch.Generator().manual_seed(expected)))
