"""Learner checkpoints are read with weights_only=True: a file that would run code is refused
before any of it runs, and the learner's own state (optimisers, schedules, RNGs) is only made of
what weights_only reads, so that a real checkpoint restores exactly."""

import random
from collections import OrderedDict

import numpy as np
import pytest
import torch

from learner.checkpoint import FORMAT, CheckpointError, load_checkpoint, save_checkpoint


class CreatesAFile:
    """Unpickling this opens (creates) `path`: what a crafted checkpoint could do."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


class NotPlainData:
    """Neither a tensor nor plain data: weights_only cannot rebuild it."""


def test_a_checkpoint_whose_pickle_would_create_a_file_is_refused(tmp_path):
    marker = tmp_path / "created_by_the_checkpoint"
    path = tmp_path / "checkpoints" / "latest.pt"
    path.parent.mkdir()
    torch.save({"format": FORMAT, "models": {}, "payload": CreatesAFile(marker)}, path)
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(path)
    message = str(error.value)
    assert str(path) in message and "weights_only=True" in message and "open" in message
    assert "\n" not in message and "weights_only=False" not in message
    assert not marker.exists()


def test_save_refuses_a_state_that_would_not_load_back(tmp_path):
    path = save_checkpoint({"version": 1}, tmp_path / "latest.pt")
    with pytest.raises(CheckpointError, match="weights_only=True"):
        save_checkpoint({"version": 2, "odd": NotPlainData()}, path)
    assert load_checkpoint(path)["version"] == 1                 # the previous one stays
    assert [p.name for p in tmp_path.iterdir()] == ["latest.pt"]  # no temporary left


PLAIN_LEAVES = (torch.Tensor, str, int, float, bool, type(None))


def leaves_outside_plain_data(value, where="state"):
    """Paths of the values that are neither containers of plain data nor plain leaves."""
    if isinstance(value, (dict, OrderedDict)):
        return [bad for key, item in value.items() for bad in leaves_outside_plain_data(item, f"{where}.{key}")]
    if isinstance(value, (list, tuple)):
        return [bad for i, item in enumerate(value) for bad in leaves_outside_plain_data(item, f"{where}[{i}]")]
    return [] if isinstance(value, PLAIN_LEAVES) and not isinstance(value, np.generic) else [where]


def _tiny_learner(compose_tiny, seed):
    from learner.config import LearnerConfig
    from learner.learner import Learner
    from learner.replay import replay_settings
    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from workers.config import ExplorerConfig

    plain = compose_tiny()
    models = ModelsConfig.from_cfg(plain)
    settings = replay_settings(ExplorerConfig.from_cfg(plain), models, ScenesConfig.from_cfg(plain).camera, None)
    return Learner(LearnerConfig.from_cfg(plain), settings, None, seed=seed)


def draws(learner):
    return (torch.rand(3).tolist(), torch.rand(3, generator=learner.generator).tolist(),
            learner.rng.random(3).tolist(), [random.random() for _ in range(3)])


@pytest.mark.parametrize("bit_generator", ["PCG64", "MT19937"])
def test_a_learner_checkpoint_is_plain_data_and_restores_every_rng(compose_tiny, tmp_path, bit_generator):
    learner = _tiny_learner(compose_tiny, seed=3)
    # MT19937's state carries a numpy array: the checkpoint must hold it as plain data.
    learner.rng = np.random.Generator(getattr(np.random, bit_generator)(5))
    coverage = learner.networks.coverage
    learner._step("coverage", sum(p.sum() for p in coverage.parameters()))    # optimiser state to save
    random.seed(11)
    state = learner.state()
    assert leaves_outside_plain_data(state) == []
    path = learner.save(tmp_path / "latest.pt")
    expected = draws(learner)
    twin = _tiny_learner(compose_tiny, seed=99)
    twin.rng = np.random.Generator(getattr(np.random, bit_generator)(0))
    twin.restore(path)
    assert draws(twin) == expected
    saved = torch.load(path, weights_only=True)["optimisers"]["coverage"]["state"]
    assert saved and all(torch.equal(saved[k]["exp_avg"], v["exp_avg"])
                         for k, v in learner.optimisers["coverage"].state_dict()["state"].items())
