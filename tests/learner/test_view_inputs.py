"""Acting and replay build the networks' view-space inputs with one builder (models.view_inputs):
fed the same stored record, the explorer's code (workers.reconstruction.Reconstruction) and the
learner's replay (learner.replay) give the occupancy and coverage networks the same tensors, bit
for bit."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

import learner.replay as replay
import workers.reconstruction as reconstruction
from learner.replay import coverage_item_gains, occupancy_item_inputs, replay_settings, sampling_kinds
from memory_store import MemorySampler, MemoryStore
from models.camera_history import unpack_history
from scenes.config import CameraConfig
from workers.depth_source import GroundTruthDepth
from workers.proxies import ProxyState
from workers.reconstruction import Reconstruction


def _sampler(tiny_memory):
    settings = replay_settings(tiny_memory["explorer"], tiny_memory["models"],
                               CameraConfig.from_dict(tiny_memory["plain"]["camera"]), None)
    store = MemoryStore.open(tiny_memory["url"], read_only=True)
    return settings, MemorySampler(store, sampling_kinds(settings.sources), seed=0, prefetch_depth=0)


def _acting(tiny_memory, proxy_xyz, packed_history, surface):
    """The explorer's reconstruction holding a record's state: these proxies with these packed
    histories, and S'_t = surface."""
    scene, models = tiny_memory["scene"], tiny_memory["models"]
    recon = Reconstruction(scene.box, scene.K, scene.height, scene.width, tiny_memory["explorer"], models,
                           tiny_memory["networks"], GroundTruthDepth(), seed=0)
    history = models.history
    recon.proxies = ProxyState(np.asarray(proxy_xyz, dtype=np.float64), history.elevation_bins, history.azimuth_bins)
    recon.proxies.history = unpack_history(packed_history, history.num_bins)
    recon.surface = SimpleNamespace(filtered=lambda: np.asarray(surface, dtype=np.float32))
    return recon


def _calls(monkeypatch, module, name):
    """Record the arguments of module.name (the original still runs)."""
    calls, original = [], getattr(module, name)

    def recording(*args, **kwargs):
        calls.append(args)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, recording)
    return calls


def _assert_same(acting, replayed):
    assert len(acting) == len(replayed)
    for a, b in zip(acting, replayed):
        if isinstance(a, torch.Tensor):
            assert a.dtype == b.dtype and a.shape == b.shape
            assert torch.equal(a, b)


def test_occupancy_inputs_of_acting_and_replay_are_the_same_tensors(tiny_memory, monkeypatch):
    settings, sampler = _sampler(tiny_memory)
    net = tiny_memory["networks"].occupancy
    checked = 0
    for step in range(3):
        batch = sampler.read("occupancy", 0, 0, step)
        replayed = occupancy_item_inputs(batch, 0, settings)
        if replayed is None:
            continue
        arrays = {name: value[0] for name, value in batch.arrays.items()}
        count = int(arrays["query_count"][0])
        index = np.asarray(arrays["query_index"][:count], dtype=np.int64)
        filtered = batch.ragged["filtered_row"].item(0)[:int(arrays["inputs_filtered_rows"][0])]
        recon = _acting(tiny_memory, arrays["proxy_xyz"][index], arrays["query_history"][:count],
                        batch.ragged["surface_xyz"].item(0)[filtered])
        fed = _calls(monkeypatch, net, "forward")
        _, features = recon.occupancy(np.asarray(arrays["view_world_T_cam"], dtype=np.float64))
        query, surface, counts, acting_features = fed[-1]
        _assert_same((query[0], surface[0], acting_features[0]), replayed[:3])
        assert torch.equal(features, replayed[2]) and int(counts[0]) == replayed[1].shape[0]
        checked += 1
    assert checked >= 2


def test_coverage_inputs_of_acting_and_replay_are_the_same_tensors(tiny_memory, monkeypatch):
    settings, sampler = _sampler(tiny_memory)
    for step in range(3):
        batch = sampler.read("coverage", 0, 0, step)
        arrays = {name: value[0] for name, value in batch.arrays.items()}
        index = np.asarray(batch.ragged["coverage_index"].item(0), dtype=np.int64)
        occupancy = torch.from_numpy(np.asarray(batch.ragged["coverage_occupancy"].item(0), dtype=np.float32))
        replayed = _calls(monkeypatch, replay, "candidate_gains")
        coverage_item_gains(tiny_memory["networks"].coverage, batch, 0, settings, torch.Generator().manual_seed(1))
        recon = _acting(tiny_memory, arrays["proxy_xyz"][index], batch.ragged["coverage_history"].item(0),
                        np.zeros((0, 3), np.float32))
        view = np.asarray(arrays["view_world_T_cam"], dtype=np.float64)
        _, features = recon.occupancy(view)
        acting = _calls(monkeypatch, reconstruction, "candidate_gains")
        recon.generator.manual_seed(1)
        recon.gains(view, np.asarray(arrays["coverage_world_T_cam"], dtype=np.float64), occupancy, features)
        # (net, query, occupancy, features, view_T_candidates, K, ...): the same tensors.
        _assert_same(acting[-1][1:6], replayed[-1][1:6])


@pytest.mark.parametrize("step", [1, 2])
def test_the_explorer_fed_the_occupancy_network_what_replay_rebuilds(tiny_memory, step):
    """The flight itself: replay's features are the very ones the explorer fed the network; its
    points differ at most by the rounding of the camera pose, stored as float32."""
    settings, sampler = _sampler(tiny_memory)
    seen = tiny_memory["captured"][step]
    batch = sampler.read("occupancy", 0, 0, step)
    query, surface, features, _ = occupancy_item_inputs(batch, 0, settings)
    count = int(batch.arrays["query_count"][0][0])
    index = np.asarray(batch.arrays["query_index"][0][:count], dtype=np.int64)
    fed = seen["fed"]
    assert torch.equal(fed["features"][index], features)
    stored = np.asarray(batch.arrays["view_world_T_cam"][0], dtype=np.float64)
    np.testing.assert_array_equal(stored, seen["world_T_cam"].astype(np.float32))
    for acting, replayed in ((fed["query"][index], query), (fed["surface"], surface)):
        assert acting.shape == replayed.shape
        ulp = torch.finfo(torch.float32).eps * max(1.0, float(replayed.abs().max()))
        assert float((acting - replayed).abs().max()) <= 2 * ulp
