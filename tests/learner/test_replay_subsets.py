"""The memory keeps per step only the proxies the coverage replay can draw and the queries'
histories; replay from them equals replay from every proxy's arrays as the explorer had them."""


import numpy as np
import pytest
import torch

from learner.config import AugmentationConfig
from learner.replay import ReplaySettings, coverage_replay_loss, sampling_kinds
from memory_store import Batch, MemorySampler, MemoryStore, MemoryWriter, RaggedArray
from models.config import ModelsConfig
from workers.explorer import Explorer
from models.networks import Networks
from workers.reconstruction import Reconstruction
from macarons_contracts.step_record import explorer_schema, macarons_store_settings


@pytest.fixture(scope="module")
def flown(tmp_path_factory, compose_tiny):
    """A tiny explorer whose occupancy is pushed below the threshold in half the box (so both
    the frustum and the occupancy condition leave proxies out), with every proxy's occupancy
    and packed history captured at each decision."""
    from scenes.config import ScenesConfig
    from scenes.scene import build_scene, scene_mesh_for
    from workers.config import ExplorerConfig

    plain = compose_tiny("explorer.steps=3")
    scenes = ScenesConfig.from_cfg(plain)
    first = scenes.scenes[0]
    scene = build_scene(scene_mesh_for(first), first, scenes.camera, first.name)
    config, models = ExplorerConfig.from_cfg(plain), ModelsConfig.from_cfg(plain)
    store = MemoryStore.create(str(tmp_path_factory.mktemp("memory") / "memory.zarr"),
                               explorer_schema(config, models, scene.height, scene.width),
                               macarons_store_settings(config, scene.height, scene.width, 2))
    captured, original = [], Reconstruction.occupancy

    def capture(recon, world_T_cam):
        occupancy, features = original(recon, world_T_cam)
        points = recon.proxies.points
        low = torch.from_numpy(points[:, 0] < np.median(points[:, 0]))
        spread = torch.from_numpy(((np.sin(97 * points @ np.array([1.0, 0.37, 0.61])) + 1) / 2).astype(np.float32))
        occupancy = torch.where(low, occupancy * 0.05, occupancy * spread)
        captured.append({"occupancy": occupancy.numpy().astype(np.float16),
                         "history": recon.proxies.packed_history()})
        return occupancy, features

    Reconstruction.occupancy = capture
    try:
        with MemoryWriter(store, 0) as writer:
            result = Explorer(config, models, Networks.fresh(models, seed=0), 0, writer,
                              depth="ground_truth").run(scene, int(scene.start_poses[0]), seed=0)
    finally:
        Reconstruction.occupancy = original
    return store, result, captured, scene, config, models


def _full(batch: Batch, captured) -> Batch:
    """The same batch with every proxy as its coverage rows (what the memory held before)."""
    parts = [captured[int(step)] for step in batch.ids.step]
    P = batch.arrays["proxy_xyz"].shape[1]

    def ragged(values):
        return RaggedArray(np.concatenate(values), np.arange(len(values) + 1, dtype=np.int64) * P)

    return Batch(kind=batch.kind, arrays=batch.arrays, ids=batch.ids, ragged={
        "coverage_index": ragged([np.arange(P, dtype=np.int32)] * len(parts)),
        "coverage_occupancy": ragged([c["occupancy"] for c in parts]),
        "coverage_history": ragged([c["history"] for c in parts])})


def test_stored_rows_are_the_drawable_proxies_and_the_queries_histories(flown):
    store, result, captured, _, _, models = flown
    threshold = models.coverage.occupancy_threshold
    for record, full in zip(result.records, captured):
        index = record.coverage_index.astype(np.int64)
        assert np.all(np.diff(index) > 0) and 0 < len(index) < len(full["occupancy"])
        np.testing.assert_array_equal(record.coverage_occupancy, full["occupancy"][index])
        np.testing.assert_array_equal(record.coverage_history, full["history"][index])
        assert np.all(record.coverage_occupancy.astype(np.float32) > threshold * 0.999)
        count = int(record.query_count[0])
        np.testing.assert_array_equal(record.query_history[:count], full["history"][record.query_index[:count]])
        assert not record.query_history[count:].any()


@pytest.mark.parametrize("augmentation", [None, AugmentationConfig(brightness=0.0, contrast=0.0, saturation=0.0,
                                                                   hue=0.0, mirror_probability=0.5,
                                                                   rotation_probability=1.0)])
def test_coverage_replay_from_the_rows_equals_replay_from_every_proxy(flown, augmentation):
    store, result, captured, scene, config, models = flown
    settings = ReplaySettings(height=scene.height, width=scene.width, K=np.asarray(scene.K), sources=2,
                              sensor_range=config.sensor_range, models=models, augmentation=augmentation)
    net = Networks.fresh(models, seed=3).coverage
    kinds = {"coverage": sampling_kinds(2)["coverage"]}
    informative = 0
    with MemorySampler(store, kinds, prefetch_depth=0) as sampler:
        for step in range(len(result.records)):
            batch = sampler.read("coverage", 0, result.records[0].trajectory, step)
            for seed in (0, 1):
                stored = coverage_replay_loss(net, batch, settings, torch.Generator().manual_seed(seed))
                every = coverage_replay_loss(net, _full(batch, captured), settings,
                                             torch.Generator().manual_seed(seed))
                if not np.any(np.asarray(batch.arrays["coverage_target"]) > 0):
                    assert stored is None and every is None      # all-zero gains supervise nothing
                    continue
                torch.testing.assert_close(stored, every, rtol=1e-5, atol=1e-6)
                assert stored.item() > 0
                informative += 1
    assert informative >= 2
