"""Sampler statistics: uniform over committed items, newest always added on top, seeded,
bounded, prefetched."""

import time

import numpy as np
import pytest
from scipy import stats

from memory_store import MemorySampler, MemoryStore, MemoryWriter, SampleTimeout, SamplingKind
from memory_store.batch import SlotView, draw_items, newest_items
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
    assert observed.sum() == 150 * 8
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


@pytest.mark.parametrize("batch_size", [1, 2, 5])
def test_draw_items_adds_the_newest_to_batch_size_uniform_draws(batch_size):
    """Two explorers, batch 1 or 2 (the presets'): the newest never take a uniform draw's place."""
    views = [SlotView(0, 0, 1, 0, 5, 0), SlotView(0, 1, 1, 1, 2, 0), SlotView(1, 0, 1, 4, 3, 0)]
    rng = np.random.default_rng(3)
    for kind, newest_index in (("step", {0: 1, 1: 2}), ("window", {0: 2 * n - 1, 1: 3 * n - 1})):
        items = draw_items(rng, KINDS[kind], views, batch_size, n)
        assert len(items) == 2 + batch_size
        assert [(v.explorer_id, v.trajectory, i, nw) for v, i, nw in items[:2]] == [
            (0, 1, newest_index[0], True), (1, 4, newest_index[1], True)]
        assert not any(nw for *_, nw in items[2:])
        assert len(draw_items(rng, KINDS[kind], views, batch_size, n, with_newest=False)) == batch_size
    # An explorer whose newest trajectory offers no window yet gives its previous one's last.
    short = [SlotView(0, 0, 1, 0, 5, 0), SlotView(0, 1, 1, 1, 1, 0)]
    assert [(v.trajectory, i) for v, i, _ in newest_items(KINDS["window"], short, n)] == [(0, 5 * n - 1)]
    assert [(v.trajectory, i) for v, i, _ in newest_items(KINDS["step"], short, n)] == [(1, 0)]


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
            assert batch.arrays["pose"].shape == (2 + 4, 4, 4, 4)
            assert batch.ids.newest.tolist() == [True, True, False, False, False, False]
            for i in range(batch.size):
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


@pytest.mark.parametrize("prefetch", [0, 2])
def test_each_batch_carries_the_step_committed_just_before_it(tmp_path, prefetch):
    """The newly acquired data: a batch sampled after a commit holds that step as its
    explorer's newest, even when its uniform draws were read ahead; so every inserted step
    is in some batch. A step is inserted by each explorer in turn."""
    store = MemoryStore.create(tmp_path / "memory.zarr", tiny.SCHEMA, tiny.SETTINGS)
    writers = [MemoryWriter(store, 0), MemoryWriter(store, 1)]
    trajectories = [tiny.begin(w) for w in writers]
    inserted, replayed = set(), set()
    with MemorySampler(store, KINDS, seed=2, prefetch_depth=prefetch) as sampler:
        for step in range(S):
            for explorer, (writer, trajectory) in enumerate(zip(writers, trajectories)):
                writer.write_step(tiny.step_record(explorer, trajectory, step))
                inserted.add((explorer, trajectory, step))
                batch = sampler.sample("step", 1)
                newest = {(int(e), int(t)): int(s) for e, t, s in
                          zip(batch.ids.explorer_id[batch.ids.newest], batch.ids.trajectory[batch.ids.newest],
                              batch.ids.step[batch.ids.newest])}
                assert newest[(explorer, trajectory)] == step
                assert batch.size == len(newest) + 1
                for i in range(batch.size):
                    assert np.array_equal(batch.arrays["occ_index"][i], tiny.step_record(
                        int(batch.ids.explorer_id[i]), int(batch.ids.trajectory[i]), int(batch.ids.step[i])
                    ).row["occ_index"])
                replayed |= set(zip(batch.ids.explorer_id.tolist(), batch.ids.trajectory.tolist(),
                                    batch.ids.step.tolist()))
    assert replayed == inserted


def test_prefetch_hands_each_draw_once_in_order(store):
    """A prefetching sampler gives the batches a sampler without prefetch builds, one after
    the other with the same seed: none twice, none skipped, and successive uniform draws differ."""
    plain = MemorySampler(store, KINDS, seed=9, prefetch_depth=0)
    expected = [plain.sample("step", 3) for _ in range(6)]
    with MemorySampler(store, KINDS, seed=9, prefetch_depth=2) as prefetching:
        got = [prefetching.sample("step", 3) for _ in range(6)]
    keys = [list(zip(b.ids.explorer_id.tolist(), b.ids.trajectory.tolist(), b.ids.step.tolist(),
                     b.ids.newest.tolist())) for b in got]
    assert keys == [list(zip(b.ids.explorer_id.tolist(), b.ids.trajectory.tolist(), b.ids.step.tolist(),
                             b.ids.newest.tolist())) for b in expected]
    uniform = [tuple(k for k in batch if not k[3]) for batch in keys]
    assert len(set(uniform)) == len(uniform)


class _ReuseWhileReadingNewest(MemorySampler):
    """Lets the writer of a one-slot ring begin its next trajectory (and commit its step 0)
    right after the sampler read the newest item from that slot."""

    def __init__(self, *args, writer, **kwargs):
        super().__init__(*args, **kwargs)
        self.writer, self.raced, self.trajectory = writer, False, None

    def _read_items(self, kind, items):
        data = super()._read_items(kind, items)
        if not self.raced and any(newest for *_, newest in items):
            self.raced = True
            self.trajectory = tiny.begin(self.writer)
            self.writer.write_step(tiny.step_record(0, self.trajectory, 0))
        return data


def test_a_newest_item_overwritten_while_read_is_read_again_once(tmp_path):
    from dataclasses import replace

    store = MemoryStore.create(tmp_path / "memory.zarr", tiny.SCHEMA, replace(tiny.SETTINGS, slots_per_explorer=1))
    writer = MemoryWriter(store, 0)
    tiny.write_trajectory(writer)
    sampler = _ReuseWhileReadingNewest(store, KINDS, prefetch_depth=0, seed=1, writer=writer)
    batch = sampler.sample("step", 3)
    assert sampler.raced and sampler.discarded_reads == 1
    assert batch.size == 1 + 3
    assert batch.ids.newest.tolist() == [True, False, False, False]
    assert (int(batch.ids.trajectory[0]), int(batch.ids.step[0])) == (sampler.trajectory, 0)
    assert np.array_equal(batch.arrays["occ_index"][0], tiny.step_record(0, sampler.trajectory, 0).row["occ_index"])
    for i in range(1, 4):        # uniform draws read before the slot was reused: the old trajectory, intact
        assert int(batch.ids.trajectory[i]) == 0 and int(batch.ids.generation[i]) == 1
        assert np.array_equal(batch.arrays["occ_index"][i],
                              tiny.step_record(0, 0, int(batch.ids.step[i])).row["occ_index"])


@pytest.mark.parametrize("kind", ["step", "window"])
def test_a_batch_larger_than_the_cache_reads_every_item(store, kind):
    """A training run died with KeyError('steps', ...): the step-table rows a batch needs were
    put in the shared cache, then read back from it after other puts had evicted them. With a
    cache of 4 entries and batches of 16 items, each batch evicts its own rows."""
    sampler = MemorySampler(store, KINDS, seed=5, prefetch_depth=0, cache_slots=1, with_newest=False)
    for _ in range(5):
        batch = sampler.sample(kind, 16)
        assert batch.size == 16
        values = batch.arrays["pose" if kind == "window" else "occ_index"]
        assert len(values) == 16
