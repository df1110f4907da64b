"""Sampler statistics: uniform over committed items, newest always in, seeded, bounded, prefetched."""

import time

import numpy as np
import pytest
from scipy import stats

from memory_store import MemorySampler, MemoryStore, MemoryWriter, SampleTimeout, SamplingKind
from memory_store.batch import SlotView, draw_items
from tests.memory_store import memory_tiny as tiny

KINDS = {
    "step": SamplingKind("step", ("occ_index",)),
    "window": SamplingKind("window", ("pose",), previous=2, following=1),
}
S, n = tiny.SETTINGS.steps_per_trajectory, tiny.SETTINGS.frames_per_step


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """Explorer 0: trajectories 0..3 (slot 0 reused, so 1, 2, 3 kept), 3 cut after 2 steps.
    Explorer 1: one whole trajectory and one with 4 steps."""
    store = MemoryStore.create(tmp_path_factory.mktemp("m") / "memory.zarr", tiny.SCHEMA, tiny.SETTINGS)
    w0, w1 = MemoryWriter(store, 0), MemoryWriter(store, 1)
    for _ in range(3):
        tiny.write_trajectory(w0)
    tiny.write_trajectory(w0, steps=2, end=False)
    tiny.write_trajectory(w1)
    tiny.write_trajectory(w1, steps=4, end=False)
    return store


# (explorer, trajectory) -> committed steps, as written above
COMMITTED = {(0, 1): S, (0, 2): S, (0, 3): 2, (1, 0): S, (1, 1): 4}
NEWEST_STEP = {0: (3, 1), 1: (1, 3)}  # explorer -> (trajectory, step)


def _universe(kind):
    if kind == "step":
        return [(e, t, s) for (e, t), c in COMMITTED.items() for s in range(c)]
    return [(e, t, f) for (e, t), c in COMMITTED.items() for f in range(2, c * n)]


@pytest.mark.parametrize("kind", ["step", "window"])
def test_uniform_over_committed_items_and_newest_always_in(store, kind):
    sampler = MemorySampler(store, KINDS, seed=11, prefetch_depth=0)
    universe = _universe(kind)
    counts = dict.fromkeys(universe, 0)
    for _ in range(150):
        batch = sampler.sample(kind, 8)
        index = batch.ids.step if kind == "step" else batch.ids.frame
        keys = list(zip(batch.ids.explorer_id.tolist(), batch.ids.trajectory.tolist(), index.tolist()))
        newest = batch.ids.newest
        assert newest.sum() == 2  # one per explorer, every batch
        for e, (t, s) in NEWEST_STEP.items():
            want = s if kind == "step" else (s + 1) * n - 1  # last target whose next frame is committed
            assert (e, t, want) in [k for k, nw in zip(keys, newest) if nw]
        for key, nw in zip(keys, newest):
            assert key in counts, f"{key} is not a committed item"
            if not nw:
                counts[key] += 1
    observed = np.array(list(counts.values()))
    assert observed.sum() == 150 * 6
    assert stats.chisquare(observed).pvalue > 1e-3
    # The test has power: a sampler uniform over slots (then over a slot's items) is rejected.
    per_slot = np.array([1.0 / len(COMMITTED) / sum(1 for u in universe if u[:2] == key[:2]) for key in counts])
    assert stats.chisquare(observed, per_slot * observed.sum()).pvalue < 1e-3


def test_draw_items_is_uniform_against_brute_force_counts():
    views = [SlotView(0, 0, 1, 0, 5, 0), SlotView(0, 1, 1, 1, 1, 0), SlotView(1, 0, 1, 0, 3, 0)]
    rng = np.random.default_rng(0)
    drawn = [(v.explorer_id, v.slot, i) for _ in range(3000)
             for v, i, nw in draw_items(rng, KINDS["step"], views, 4, n) if not nw]
    keys = sorted(set(drawn))
    assert keys == sorted([(0, 0, s) for s in range(5)] + [(0, 1, 0)] + [(1, 0, s) for s in range(3)])
    assert stats.chisquare([drawn.count(k) for k in keys]).pvalue > 1e-3
    assert draw_items(rng, KINDS["step"], [SlotView(0, 0, 1, 0, 0, 0)], 4, n) == []


def test_seeded(store):
    def ids(seed):
        sampler = MemorySampler(store, KINDS, seed=seed, prefetch_depth=0)
        return [sampler.sample("step", 6).ids.step.tolist() for _ in range(5)]

    assert ids(1) == ids(1)
    assert ids(1) != ids(2)


def test_prefetch_gives_the_same_kind_of_batches(store):
    with MemorySampler(store, KINDS, seed=4, prefetch_depth=2) as sampler:
        for _ in range(5):
            batch = sampler.sample("window", 4)
            assert batch.arrays["pose"].shape == (4, 4, 4, 4)
            for i in range(4):
                e, t, f = int(batch.ids.explorer_id[i]), int(batch.ids.trajectory[i]), int(batch.ids.frame[i])
                want = np.stack([tiny.frame_arrays(e, t, g)["pose"] for g in range(f - 2, f + 2)])
                assert np.array_equal(batch.arrays["pose"][i], want)


@pytest.mark.parametrize("prefetch", [0, 2])
def test_empty_memory_times_out_within_the_bound(tmp_path, prefetch):
    store = MemoryStore.create(tmp_path / "empty.zarr", tiny.SCHEMA, tiny.SETTINGS)
    tiny.begin(MemoryWriter(store, 0))  # a trajectory begun, nothing committed
    with MemorySampler(store, KINDS, prefetch_depth=prefetch, batch_timeout_s=0.3) as sampler:
        start = time.monotonic()
        with pytest.raises(SampleTimeout):
            sampler.sample("step", 2)
        assert time.monotonic() - start < 1.5


def test_kinds_are_validated_against_the_schema(store):
    with pytest.raises(ValueError, match="no array 'nope'"):
        MemorySampler(store, {"x": SamplingKind("step", ("nope",))})
    with pytest.raises(ValueError, match="window mode reads frame arrays only"):
        MemorySampler(store, {"x": SamplingKind("window", ("occ_index",))})
    with pytest.raises(KeyError, match="unknown sampling kind"):
        MemorySampler(store, KINDS, prefetch_depth=0).sample("depth", 2)
