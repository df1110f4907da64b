"""The Depth Hints cache: the same hints as the sweep, the same loss and gradients as the
uncached replay, exact under the mirror up to float ties, never a stale hint for a reused slot."""

import contextlib
from dataclasses import replace

import numpy as np
import pytest
import torch

from learner.augmentation import flip_images, mirror_world_T_cam
from learner.config import AugmentationConfig, LearnerConfig
from learner.hint_cache import HintCache, window_sweep, window_tensors
from learner.learner import Learner
from learner.replay import depth_replay_loss, replay_settings, sampling_kinds
from memory_store import MemorySampler, MemoryStore
from memory_store.batch import Batch, BatchIds
from models.loss_kernels import reference
from models.cost_volume import plane_depths
from scenes.config import CameraConfig


@pytest.fixture(scope="module")
def replay(tiny_memory):
    plain = tiny_memory["plain"]
    settings = replay_settings(tiny_memory["explorer"], tiny_memory["models"], CameraConfig.from_dict(plain["camera"]),
                               None)
    sampler = MemorySampler(MemoryStore.open(tiny_memory["url"], read_only=True), sampling_kinds(settings.sources),
                            seed=0, prefetch_depth=0)
    return settings, sampler, plain


def _cache(settings) -> HintCache:
    return HintCache(settings.models.depth, settings.K, settings.sources, 1 << 30)


def _batch(items: list[Batch], **ids) -> Batch:
    """The items stacked into one batch, ids replaced where given ((B,) each)."""
    arrays = {name: np.concatenate([b.arrays[name] for b in items]) for name in items[0].arrays}
    stacked = BatchIds(**{f: np.concatenate([getattr(b.ids, f) for b in items]) for f in BatchIds.__dataclass_fields__})
    return Batch("depth", arrays, {}, replace(stacked, **{k: np.asarray(v) for k, v in ids.items()}))


def _alone(settings, batch: Batch, i: int):
    frames, poses = window_tensors(batch.arrays["rgb"][i], batch.arrays["world_T_cam"][i])
    K = torch.from_numpy(np.asarray(settings.K, dtype=np.float32))[None]
    return window_sweep(frames[None], poses[None], K, settings.sources, settings.models.depth)


def test_cached_hints_are_the_sweep_of_each_window_and_swept_once(replay):
    settings, sampler, _ = replay
    batch = _batch([sampler.read("depth", 0, 0, f) for f in (2, 3, 5)])
    cache = _cache(settings)
    depth, error = cache.hints(batch)
    assert (cache.hits, cache.misses, len(cache)) == (0, 3, 3)
    for i in range(3):
        alone_depth, alone_error = _alone(settings, batch, i)
        assert torch.equal(depth[i], alone_depth[0]) and torch.equal(error[i], alone_error[0])
    again = cache.hints(_batch([sampler.read("depth", 0, 0, f) for f in (5, 2)]))
    assert (cache.hits, cache.misses) == (2, 3)
    assert torch.equal(again[0][0], depth[2]) and torch.equal(again[1][1], error[0])
    # A byte per pixel for the plane and four for its error.
    assert cache.bytes == 3 * 5 * settings.height * settings.width


def test_with_the_same_hints_the_loss_and_gradients_are_the_uncached_replays(replay, tiny_memory):
    settings, sampler, _ = replay
    batch = _batch([sampler.read("depth", 0, 0, f) for f in (2, 4, 5)])
    # Colour jitter on, mirror off: jitter reaches the network only, so both paths sweep the same frames.
    settings = replace(settings, augmentation=AugmentationConfig(mirror_probability=0.0))
    net = tiny_memory["networks"].depth
    results = []
    for hints in (None, _cache(settings)):
        net.zero_grad(set_to_none=True)
        with reference() if hints is None else contextlib.nullcontext():
            loss = depth_replay_loss(net, batch, settings, torch.Generator().manual_seed(4), hints)
        loss.backward()
        results.append((loss.detach(), [p.grad.clone() for p in net.parameters()]))
    torch.testing.assert_close(results[1][0], results[0][0])
    for new, old in zip(results[1][1], results[0][1]):
        torch.testing.assert_close(new, old)
    assert float(results[0][0]) > 0 and any(float(g.abs().max()) > 0 for g in results[0][1])


def test_the_hint_of_a_mirrored_window_is_the_flipped_hint_but_for_ties(replay):
    """Exactly: hint(mirrored window) = flip(hint(window)), errors to float rounding, and the
    winning plane the same but where another plane's error is within that rounding of it."""
    settings, sampler, _ = replay
    cfg = settings.models.depth
    batch = _batch([sampler.read("depth", 0, 0, f) for f in (2, 4, 5)])
    K = torch.from_numpy(np.asarray(settings.K, dtype=np.float32)).expand(3, 3, 3)
    plain = [window_tensors(batch.arrays["rgb"][i], batch.arrays["world_T_cam"][i]) for i in range(3)]
    mirrored = [window_tensors(flip_images(batch.arrays["rgb"][i]), mirror_world_T_cam(batch.arrays["world_T_cam"][i]))
                for i in range(3)]
    depth, error = window_sweep(torch.stack([f for f, _ in plain]), torch.stack([p for _, p in plain]), K,
                                settings.sources, cfg)
    m_depth, m_error = window_sweep(torch.stack([f for f, _ in mirrored]), torch.stack([p for _, p in mirrored]), K,
                                    settings.sources, cfg)
    torch.testing.assert_close(m_error, error.flip(-1), rtol=1e-4, atol=1e-4)
    # Where the winners differ, the two planes' errors (each plane swept alone) tie within that rounding.
    planes = plane_depths(cfg.d_min, cfg.d_max, cfg.hint_planes, spacing="log")
    volume = torch.stack([window_sweep(torch.stack([f for f, _ in plain]), torch.stack([p for _, p in plain]), K,
                                       settings.sources, replace(cfg, hint_planes=2, d_min=float(d), d_max=float(d)))[1]
                          for d in planes])                                   # (D, B, H, W)
    winner, m_winner = (torch.searchsorted(planes, d[:, 0].contiguous()) for d in (depth, m_depth.flip(-1)))
    gap = (volume.gather(0, winner[None]) - volume.gather(0, m_winner[None]))[0].abs()
    assert float(gap.max()) <= 1e-4


def test_a_slot_overwritten_by_a_newer_trajectory_is_not_served_a_stale_hint(replay):
    settings, sampler, _ = replay
    first, other = sampler.read("depth", 0, 0, 3), sampler.read("depth", 0, 0, 5)
    cache = _cache(settings)
    stale = cache.hints(first)
    # The same explorer, slot and target frame, a newer generation (a newer trajectory) and other frames.
    newer = _batch([other], generation=first.ids.generation + 1, trajectory=first.ids.trajectory + 2,
                   frame=first.ids.frame)
    got = cache.hints(newer)
    expected = _alone(settings, other, 0)
    assert torch.equal(got[0], expected[0]) and torch.equal(got[1], expected[1])
    assert not torch.equal(got[1], stale[1])
    assert len(cache) == 1 and cache.misses == 2             # the older generation's hint was dropped
    # A batch read under the old generation before the overwrite still gets its own window's hint.
    late = cache.hints(first)
    assert torch.equal(late[1], stale[1]) and len(cache) == 1


def test_the_learner_sweeps_each_window_once_and_hint_cache_mb_0_turns_it_off(replay):
    settings, sampler, plain = replay
    config = LearnerConfig.from_dict(plain["learner"], {"depth": 1, "occupancy": 0, "coverage": 0})
    learner = Learner(config, settings, sampler, seed=0)
    learner.update("depth")
    cache = learner._hint_cache()
    assert cache is not None and cache.misses == len(cache) > 0
    assert Learner(replace(config, hint_cache_mb=0), settings, sampler, seed=0)._hint_cache() is None
    from macarons_config.errors import ConfigError

    with pytest.raises(ConfigError, match="learner.hint_cache_mb"):
        LearnerConfig.from_dict({**plain["learner"], "hint_cache_mb": -1})
