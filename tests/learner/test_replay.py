"""Replay rebuilds each network's inputs from the memory as the explorer had them; updates,
checkpoints and the cube initialisation."""

import numpy as np
import pytest
import torch

from learner.config import LearnerConfig
from learner.learner import Learner
from learner.augmentation import turn_about_up
from learner.replay import (SceneAugmentation, coverage_replay_loss, depth_replay_loss, occupancy_item_inputs,
                            replay_settings, sampling_kinds, with_arrays)
from models.camera_history import encode_history, unpack_history
from scenes.camera import invert_rigid
from memory_store import MemorySampler, MemoryStore
from scenes.config import CameraConfig
from macarons_contracts.step_record import read_step


def _setup(tiny_memory, augment=False, replay=None, learner=None):
    plain = tiny_memory["plain"]
    config = LearnerConfig.from_dict({**plain["learner"], **(learner or {})}, replay or plain["replay"])
    settings = replay_settings(tiny_memory["explorer"], tiny_memory["models"], CameraConfig.from_dict(plain["camera"]),
                               config.augmentation if augment else None)
    store = MemoryStore.open(tiny_memory["url"], read_only=True)
    sampler = MemorySampler(store, sampling_kinds(settings.sources), seed=0, prefetch_depth=0)
    return config, settings, sampler, store


def test_occupancy_inputs_rebuilt_from_the_slot_are_the_explorers(tiny_memory):
    config, settings, sampler, store = _setup(tiny_memory)
    checked = 0
    for step in range(3):
        batch = sampler.read("occupancy", 0, 0, step)
        record = read_step(store, 0, 0, step)
        inputs = occupancy_item_inputs(batch, 0, settings)
        seen = tiny_memory["captured"][step]
        if inputs is None:
            assert record.query_count[0] == 0 or record.inputs_filtered_rows[0] == 0
            continue
        query, surface, features, target = inputs
        count = int(record.query_count[0])
        index = record.query_index[:count]
        np.testing.assert_allclose(query.numpy(), seen["proxies"][index], atol=1e-5)
        np.testing.assert_allclose(features.numpy(), seen["features"][index], atol=1e-4)
        # S'_t as a set (the network is order-free).
        assert surface.shape == seen["surface"].shape
        np.testing.assert_allclose(np.sort(surface.numpy(), axis=0), np.sort(seen["surface"], axis=0), atol=1e-5)
        np.testing.assert_array_equal(target.numpy(), record.query_occupancy[:count])
        checked += 1
    assert checked >= 2


def test_mirrored_occupancy_inputs_are_the_mirror_image(tiny_memory):
    config, settings, sampler, _ = _setup(tiny_memory)
    batch = sampler.read("occupancy", 0, 0, 2)
    plain = occupancy_item_inputs(batch, 0, settings)
    mirrored = occupancy_item_inputs(batch, 0, settings, SceneAugmentation(mirror=True))
    flip = torch.tensor([-1.0, 1.0, 1.0])
    torch.testing.assert_close(mirrored[0], plain[0] * flip, atol=1e-5, rtol=0)   # view space: x flips
    torch.testing.assert_close(mirrored[1], plain[1] * flip, atol=1e-5, rtol=0)
    assert torch.equal(mirrored[3], plain[3])


def test_turn_about_up_is_the_analytic_rotation():
    turn = turn_about_up(np.array([0.0, 0.0, 2.0]), np.pi / 2, np.array([1.0, 0.0, 5.0]))
    np.testing.assert_allclose(turn @ [2.0, 0.0, 0.0, 1.0], [1.0, 1.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(turn @ [1.0, 0.0, -3.0, 1.0], [1.0, 0.0, -3.0, 1.0], atol=1e-12)  # the axis stays
    np.testing.assert_allclose(turn[:3, :3] @ turn[:3, :3].T, np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="non-zero"):
        turn_about_up(np.zeros(3), 1.0, np.zeros(3))


def test_turned_occupancy_inputs_are_the_turned_scene_seen_from_the_same_camera(tiny_memory):
    """Turning by k azimuth sectors about z must equal, independently: the world points
    turned about the camera's vertical, and history bins shifted by k sectors."""
    config, settings, sampler, _ = _setup(tiny_memory)
    batch = with_arrays(sampler.read("occupancy", 0, 0, 2), up=np.array([[0.0, 0.0, 1.0]], np.float32))
    hist = settings.models.history
    k = 3
    angle = 2 * np.pi * k / hist.azimuth_bins
    plain = occupancy_item_inputs(batch, 0, settings)
    turned = occupancy_item_inputs(batch, 0, settings, SceneAugmentation(angle=angle))
    view = np.asarray(batch.arrays["view_world_T_cam"][0], np.float64)
    centre = view[:3, 3]
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    count = int(batch.arrays["query_count"][0][0])
    index = np.asarray(batch.arrays["query_index"][0][:count], np.int64)
    world = np.asarray(batch.arrays["proxy_xyz"][0][index], np.float64)
    cam_T_world = invert_rigid(view)
    expected_query = ((world - centre) @ rotation.T + centre) @ cam_T_world[:3, :3].T + cam_T_world[:3, 3]
    np.testing.assert_allclose(turned[0].numpy(), expected_query, atol=1e-5)
    # Distances to the camera and between points are those of the unturned inputs (rigid, about the camera).
    np.testing.assert_allclose(np.linalg.norm(turned[0].numpy(), axis=1), np.linalg.norm(plain[0].numpy(), axis=1),
                               atol=1e-5)
    assert not np.allclose(turned[0].numpy(), plain[0].numpy(), atol=1e-3)
    history = unpack_history(batch.arrays["query_history"][0][:count], hist.num_bins)
    shifted = torch.zeros_like(history)
    for e in range(hist.elevation_bins):
        for a in range(hist.azimuth_bins):
            shifted[:, e * hist.azimuth_bins + (a + k) % hist.azimuth_bins] = history[:, e * hist.azimuth_bins + a]
    expected_features = encode_history(shifted, torch.from_numpy(cam_T_world[:3, :3].astype(np.float32)),
                                       hist.sh_degrees, hist.elevation_bins, hist.azimuth_bins)
    torch.testing.assert_close(turned[2], expected_features, atol=1e-4, rtol=1e-4)
    assert torch.equal(turned[3], plain[3])                    # occupancy targets do not move


def test_each_replay_loss_is_finite_and_trains(tiny_memory):
    config, settings, sampler, _ = _setup(tiny_memory, augment=True)
    learner = Learner(config, settings, sampler, seed=0)
    for name in ("depth", "occupancy", "coverage"):
        before = [p.detach().clone() for p in getattr(learner.networks, name).parameters()]
        result = learner.update(name)
        assert result.loss is not None and np.isfinite(result.loss) and result.loss >= 0
        after = list(getattr(learner.networks, name).parameters())
        assert any(not torch.equal(a, b) for a, b in zip(after, before)), name
    assert learner.updates == {"depth": 1, "occupancy": 1, "coverage": 1}


def test_depth_window_targets_the_middle_frame(tiny_memory):
    config, settings, sampler, store = _setup(tiny_memory)
    batch = sampler.read("depth", 0, 0, 3)                 # target frame 3, sources 1, 2, next 4
    n = store.settings.frames_per_step
    frames = [read_step(store, 0, 0, (f - 1) // n).world_T_cam[(f - 1) % n] for f in (1, 2, 3, 4)]
    np.testing.assert_array_equal(batch.arrays["world_T_cam"][0], np.stack(frames))
    loss = depth_replay_loss(tiny_memory["networks"].depth, batch, settings, torch.Generator())
    assert torch.isfinite(loss)


def test_learner_follows_the_rate_limiter_and_checkpoints_round_trip(tiny_memory, tmp_path):
    config, settings, sampler, _ = _setup(tiny_memory, replay={"depth": 2, "occupancy": 1, "coverage": 1},
                                          learner={"publish_every": 2, "checkpoint_every": 3})
    learner = Learner(config, settings, sampler, seed=0, checkpoint_dir=tmp_path)
    inserts = 2
    while learner.train_step(inserts) is not None:
        pass
    assert learner.updates == {"depth": 4, "occupancy": 2, "coverage": 2}
    assert learner.version == 4 and (tmp_path / "latest.pt").is_file()
    learner.save()
    twin = Learner(config, settings, sampler, seed=123, checkpoint_dir=tmp_path)
    twin.restore(tmp_path / "latest.pt")
    assert twin.updates == learner.updates and twin.version == learner.version
    for name in ("depth", "occupancy", "coverage"):
        mine, theirs = learner.weights()[name], twin.weights()[name]
        assert all(torch.equal(mine[k], theirs[k]) for k in mine)
        assert twin.schedulers[name].last_epoch == learner.schedulers[name].last_epoch
        assert (twin.optimisers[name].state_dict()["state"].keys()
                == learner.optimisers[name].state_dict()["state"].keys())
    assert torch.equal(twin.generator.get_state(), learner.generator.get_state())


def test_cube_initialisation_has_perfect_targets_and_lowers_the_occupancy_loss(tiny_memory):
    from learner.initialisation import cube_scene

    config, settings, _, _ = _setup(tiny_memory, learner={"initialisation": {"iterations": 12, "proxies": 500,
                                                                             "surface_points": 500}})
    scene = cube_scene(config.initialisation, settings.K, settings.height, settings.width, 2.0,
                       np.random.default_rng(0))
    assert 0 < scene.occupied.mean() < 0.6
    assert scene.coverage_target[0] == 0 and scene.coverage_target[1:].max() > 0
    assert scene.sees_surface[0].any()
    learner = Learner(config, settings, None, seed=0)
    losses = learner.initialise()
    assert len(losses) == 12 and learner.initialised
    first, last = np.mean([l[0] for l in losses[:3]]), np.mean([l[0] for l in losses[-3:]])
    assert last < first


def test_occupancy_targets_follow_the_newest_carving_of_the_trajectory(tiny_memory):
    from learner.replay import newest_occupancy_targets

    config, settings, sampler, store = _setup(tiny_memory)
    newest = read_step(store, 0, 0, 2)
    changed = 0
    for step in range(2):
        batch = sampler.read("occupancy", 0, 0, step)
        record = read_step(store, 0, 0, step)
        count = int(record.query_count[0])
        targets = newest_occupancy_targets(store, batch)[0, :count]
        carving = newest.proxy_carving[record.query_index[:count]]
        expected = np.where(carving == 0, record.query_occupancy[:count], (carving == 2).astype(np.uint8))
        np.testing.assert_array_equal(targets, expected)
        changed += int(np.sum(targets != record.query_occupancy[:count]))
    last = sampler.read("occupancy", 0, 0, 2)
    np.testing.assert_array_equal(newest_occupancy_targets(store, last)[0], last.arrays["query_occupancy"][0])
    assert changed > 0          # the newest step did revise some earlier targets


def test_coverage_items_with_all_zero_gains_are_left_out_of_the_loss(tiny_memory):
    """The scale-free coverage loss of an all-zero target is 1 for any prediction, with a zero
    gradient: such items are skipped, a batch of only them supervises nothing (None), and a
    batch mixing both has exactly the loss of its informative items."""
    from memory_store.batch import Batch
    from models.config import ModelsConfig
    from models.coverage_net import CoverageNet

    _, settings, sampler, _ = _setup(tiny_memory)
    net = CoverageNet(ModelsConfig.from_cfg(tiny_memory["plain"]).coverage)
    batch = sampler.read("coverage", 0, 0, 1)
    target = np.asarray(batch.arrays["coverage_target"][0], dtype=np.float32)
    if not np.any(target > 0):
        batch = with_arrays(batch, coverage_target=np.array([[0, 3, 5, 2, 7][:target.size]], dtype=np.float32))
    zero = with_arrays(batch, coverage_target=np.zeros_like(batch.arrays["coverage_target"]))
    assert coverage_replay_loss(net, zero, settings, torch.Generator().manual_seed(0)) is None

    def stacked(*items):
        arrays = {k: np.concatenate([np.asarray(b.arrays[k]) for b in items]) for k in items[0].arrays}
        ragged = {}
        for k, v in items[0].ragged.items():
            parts = [b.ragged[k].item(0) for b in items]
            splits = np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64)
            ragged[k] = type(v)(values=np.concatenate(parts), row_splits=splits)
        from dataclasses import fields
        ids = type(items[0].ids)(**{f.name: np.concatenate([getattr(b.ids, f.name) for b in items])
                                    for f in fields(items[0].ids)})
        return Batch(kind=items[0].kind, arrays=arrays, ragged=ragged, ids=ids)

    alone = coverage_replay_loss(net, batch, settings, torch.Generator().manual_seed(3))
    mixed = coverage_replay_loss(net, stacked(zero, batch, zero), settings, torch.Generator().manual_seed(3))
    assert alone is not None and float(alone.detach()) > 0
    assert torch.allclose(mixed, alone)
    # The skipped items would have scored exactly 1 with no gradient: nothing lost.
    from models.coverage_net import coverage_loss
    predicted = torch.rand(1, target.size, requires_grad=True)
    loss = coverage_loss(predicted, torch.zeros(1, target.size))
    loss.backward()
    assert float(loss.detach()) == pytest.approx(1.0) and float(predicted.grad.abs().max()) < 1e-6
