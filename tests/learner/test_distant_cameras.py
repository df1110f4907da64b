"""Distant cameras of the coverage replay (learner/distant_cameras.py): their gains are the
explorer's own count, recounted against the replayed step's S_t, checked against the explorer's
stored targets and against a brute-force count; their poses are the stored pose frames."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist


@pytest.fixture(scope="module")
def flown(tmp_path_factory, compose_tiny):
    from memory_store import MemoryStore, MemoryWriter
    from models.networks import Networks
    from tests.learner.conftest import empty_tiny_memory
    from workers.explorer import Explorer

    plain = compose_tiny("explorer.steps=6", "explorer.coverage_proxies=all")
    scene, explorer, models, url, store = empty_tiny_memory(tmp_path_factory.mktemp("distant"), plain)
    with MemoryWriter(store, 0) as writer:
        result = Explorer(explorer, models, Networks.fresh(models, seed=0), 0, writer,
                          depth="ground_truth").run(scene, int(scene.start_poses[0]), seed=0)
    return {"store": MemoryStore.open(url), "result": result, "explorer": explorer, "models": models}


def _coverage_batch(store, step):
    from learner.replay import sampling_kinds
    from memory_store import MemorySampler

    sampler = MemorySampler(store, sampling_kinds(2), seed=0)
    try:
        return sampler.read("coverage", 0, 0, step)
    finally:
        sampler.close()


def _generation(store):
    from memory_store import layout

    return int(store.read_commit_table(0)[0, layout.GENERATION])


def _slot_box(store):
    from memory_store import read_slot_array

    return read_slot_array(store, 0, 0, "box") / read_slot_array(store, 0, 0, "scale")[0]


def _rows(store, last):
    from memory_store import read_rows

    return read_rows(store, 0, 0, ("surface_xyz", "surface_frame"), last)


def _brute_gain(points, surface, minimum, maximum, epsilon):
    points = np.asarray(points, np.float64)
    inside = np.all((points >= minimum) & (points <= maximum), axis=1)
    if len(surface):
        far = cdist(points, np.asarray(surface, np.float64)).min(axis=1) > epsilon
    else:
        far = np.ones(len(points), bool)
    fresh = points[inside & far]
    cells = {tuple(c) for c in np.floor((fresh - minimum) / epsilon).astype(np.int64)}
    return len(cells)


def test_recounting_a_steps_own_frames_gives_the_explorers_targets(flown):
    from learner.distant_cameras import step_gains

    store, records, n = flown["store"], flown["result"].records, flown["explorer"].frames_per_step
    box, rows = _slot_box(store), _rows(store, len(records) - 1)
    compared = 0
    for record in records:
        frames = [record.step * n + 1 + j for j in range(n)]
        gains = step_gains(rows["surface_xyz"], rows["surface_frame"], record.step, n, frames, box[0], box[1],
                           flown["explorer"].epsilon)
        np.testing.assert_array_equal(gains, record.coverage_target[1:])
        compared += int(np.sum(record.coverage_target[1:] > 0))
    assert compared >= 3           # not only zero gains


def test_distant_cameras_are_the_pose_frames_with_brute_force_gains(flown):
    from learner.distant_cameras import DistantCameraCache

    store, records, eps = flown["store"], flown["result"].records, flown["explorer"].epsilon
    n = flown["explorer"].frames_per_step
    box, rows = _slot_box(store), _rows(store, len(records) - 1)
    step = 2
    batch = DistantCameraCache(store, steps=2, epsilon=eps).with_distant_cameras(_coverage_batch(store, step))
    poses = batch.ragged["distant_world_T_cam"].item(0)
    targets = batch.ragged["distant_target"].item(0)
    distant = [0, 1, 3, 4]
    np.testing.assert_array_equal(poses, np.stack([records[d].world_T_cam[-1] for d in distant]))
    s_t = rows["surface_xyz"][rows["surface_frame"] <= step * n]
    assert len(s_t) == int(records[step].inputs_surface_rows[0])
    expected = [_brute_gain(rows["surface_xyz"][rows["surface_frame"] == (d + 1) * n], s_t, box[0], box[1], eps)
                for d in distant]
    np.testing.assert_array_equal(targets, np.array(expected, dtype=np.float32))
    assert expected[2] > 0 or expected[3] > 0     # later steps see what step 2 had not
    assert max(expected[:2]) <= min(expected[2:]) or sum(expected[:2]) < sum(expected[2:])


def test_a_reused_slot_gives_no_distant_camera(flown):
    from dataclasses import replace

    from learner.distant_cameras import DistantCameraCache

    store = flown["store"]
    batch = _coverage_batch(store, 2)
    stale = replace(batch.ids, generation=batch.ids.generation + 1)
    from memory_store.batch import Batch
    found = DistantCameraCache(store, 2, 0.02).item(Batch(batch.kind, batch.arrays, batch.ragged, stale).ids, 0)
    assert found.target.shape == (0,) and found.world_T_cam.shape == (0, 4, 4)
    assert len(DistantCameraCache(store, 2, 0.02).item(batch.ids, 0).target) == 4


def test_the_last_step_has_only_earlier_distant_cameras(flown):
    from learner.distant_cameras import distant_steps_of

    assert distant_steps_of(5, 5, 3) == [2, 3, 4]
    assert distant_steps_of(0, 5, 2) == [1, 2]
    assert distant_steps_of(3, 3, 0) == []


def test_coverage_proxies_all_stores_every_proxy_above_the_threshold(flown):
    from workers.step_record import coverage_candidates

    occupancy = np.array([0.05, 0.5, 0.2, 0.09], dtype=np.float16)
    np.testing.assert_array_equal(coverage_candidates(np.zeros((4, 3)), occupancy, None, np.eye(3), 9, 16, 1.0, 0.1),
                                  [1, 2])
    for record in flown["result"].records:
        index = np.asarray(record.coverage_index)
        assert np.all(record.coverage_occupancy >= np.float16(0.1) * np.float16(1 - 1e-3))
        assert len(index) == len(np.unique(index))


def test_the_coverage_loss_sees_the_distant_cameras(flown):
    import torch

    from learner.distant_cameras import DistantCameraCache
    from learner.replay import coverage_item_gains, coverage_targets, replay_settings
    from models.networks import Networks
    from scenes.config import CameraConfig

    from tests.learner.conftest import tiny_config

    store, models = flown["store"], flown["models"]
    camera = CameraConfig.from_dict(tiny_config()["camera"])
    settings = replay_settings(flown["explorer"], models, camera, None, distant_steps=2)
    batch = DistantCameraCache(store, 2, settings.epsilon).with_distant_cameras(_coverage_batch(store, 2))
    generator = torch.Generator().manual_seed(0)
    gains = coverage_item_gains(Networks.fresh(models, 0).coverage, batch, 0, settings, generator)
    assert gains.shape == (flown["explorer"].frames_per_step + 1 + 4,)
    assert coverage_targets(batch, 0).shape == gains.shape


def test_distant_cameras_need_every_proxy_stored(tmp_path, compose_tiny):
    from macarons_config.errors import ConfigError
    from macarons_launch.config import plain_config
    from macarons_launch.plan import plan_of

    plain = plain_config(compose_tiny("learner.coverage_distant_steps=2"))
    with pytest.raises(ConfigError, match="learner.coverage_distant_steps.*coverage_proxies=all"):
        plan_of(plain, tmp_path, False, "train")
    plan_of(plain_config(compose_tiny("learner.coverage_distant_steps=2", "explorer.coverage_proxies=all")),
            tmp_path, False, "train")


def _ids(store, step):
    return _coverage_batch(store, step).ids


def test_the_cache_counts_every_step_as_the_uncached_count_does(flown):
    from learner.distant_cameras import DistantCameraCache, distant_steps_of, step_gains

    store, eps, n = flown["store"], flown["explorer"].epsilon, flown["explorer"].frames_per_step
    newest = len(flown["result"].records) - 1
    box, rows = _slot_box(store), _rows(store, newest)
    cache = DistantCameraCache(store, steps=3, epsilon=eps)
    nonzero = 0
    for step in [4, 0, 2, 5, 1, 3, 2, 4]:              # revisits: the kept counts are asked again
        distant = distant_steps_of(step, newest, 3)
        expected = step_gains(rows["surface_xyz"], rows["surface_frame"], step, n, [(d + 1) * n for d in distant],
                              box[0], box[1], eps)
        found = cache.item(_ids(store, step), 0)
        np.testing.assert_array_equal(found.target, expected)
        nonzero += int(np.sum(expected > 0))
    assert nonzero >= 3


def test_the_cache_reads_again_steps_committed_after_it_read(flown):
    from learner.distant_cameras import DistantCameraCache, _TrajectoryGains

    store, eps = flown["store"], flown["explorer"].epsilon
    cache = DistantCameraCache(store, steps=2, epsilon=eps)
    key = (0, 0, _generation(store))
    # As if the cache had read the trajectory while steps 0 .. 2 only were committed.
    cache._trajectories[key] = _TrajectoryGains.read(store, *key, through=2)
    found = cache.item(_ids(store, 2), 0)
    assert cache._trajectories[key].through == len(flown["result"].records) - 1
    fresh = DistantCameraCache(store, steps=2, epsilon=eps).with_distant_cameras(_coverage_batch(store, 2))
    np.testing.assert_array_equal(found.target, fresh.ragged["distant_target"].item(0))
    np.testing.assert_array_equal(found.world_T_cam, fresh.ragged["distant_world_T_cam"].item(0))
    assert len(found.target) == 4
