"""The ring keeps the last K trajectories; reusing a slot first invalidates it; readers never mix."""

import numpy as np
import pytest

from memory_store import MemorySampler, MemoryStore, MemoryWriter, SamplingKind
from memory_store.sampler import MemorySampler as _Sampler
from tests.memory_store import memory_tiny as tiny

K = tiny.SETTINGS.slots_per_explorer
STEP = {"step": SamplingKind("step", ("occ_index", "proxy"))}


@pytest.fixture
def store(tmp_path):
    return MemoryStore.create(tmp_path / "memory.zarr", tiny.SCHEMA, tiny.SETTINGS)


def test_ring_drops_the_oldest_and_keeps_k(store):
    writer = MemoryWriter(store, 0)
    written = [tiny.write_trajectory(writer) for _ in range(K + 2)]
    assert written == list(range(K + 2))
    stats = store.stats()[0]
    assert (stats.trajectories, stats.complete_trajectories) == (K, K)
    assert stats.committed_steps == K * tiny.SETTINGS.steps_per_trajectory
    table = store.read_commit_table(0)
    assert sorted(table[:K, 1].tolist()) == written[-K:]
    assert table[K, :2].tolist() == [(K + 2) * tiny.SETTINGS.steps_per_trajectory, K + 2]  # totals row
    assert stats.inserted_steps == (K + 2) * tiny.SETTINGS.steps_per_trajectory
    assert table[0, 0] == 2 and table[1, 0] == 2 and table[2, 0] == 1  # generations
    sampler = MemorySampler(store, STEP, prefetch_depth=0)
    assert sampler.inserted_steps() == (K + 2) * tiny.SETTINGS.steps_per_trajectory
    seen = set()
    for _ in range(20):
        seen |= set(sampler.sample("step", 6).ids.trajectory.tolist())
    assert seen == set(written[-K:])
    with pytest.raises(KeyError):
        sampler.read("step", 0, written[0], 0)


def test_reused_slot_is_invisible_until_its_first_commit(store):
    writer = MemoryWriter(store, 0)
    for _ in range(K):
        tiny.write_trajectory(writer)
    sampler = MemorySampler(store, STEP, prefetch_depth=0)
    reused = tiny.begin(writer)  # slot 0, which held trajectory 0
    assert store.read_commit_table(0)[0, :4].tolist() == [2, reused, 0, 0]
    trajectories = set()
    for _ in range(20):
        trajectories |= set(sampler.sample("step", 6).ids.trajectory.tolist())
    assert trajectories == {1, 2}
    writer.write_step(tiny.step_record(0, reused, 0))
    batch = sampler.sample("step", 4)
    newest = batch.ids.newest
    assert newest.sum() == 1 and batch.ids.trajectory[newest].tolist() == [reused]
    assert batch.ids.step[newest].tolist() == [0]


class _WriterBetweenReads(_Sampler):
    """Lets the writer reuse a slot right after the sampler read from it (the race to guard)."""

    def __init__(self, *args, writer, **kwargs):
        super().__init__(*args, **kwargs)
        self.writer, self.raced = writer, False

    def _read_items(self, kind, items):
        data = super()._read_items(kind, items)
        if not self.raced and any(view.trajectory == 0 for view, _, _ in items):
            self.raced = True
            tiny.begin(self.writer)  # invalidates slot 0 and overwrites its proxy points
        return data


def test_reader_discards_an_item_whose_slot_was_reused_meanwhile(store):
    writer = MemoryWriter(store, 0)
    for _ in range(K):
        tiny.write_trajectory(writer)
    sampler = _WriterBetweenReads(store, STEP, prefetch_depth=0, writer=writer, with_newest=False, seed=1)
    batches = [sampler.sample("step", 8) for _ in range(3)]
    assert sampler.raced and sampler.discarded_reads >= 1
    for batch in batches:
        for i in range(batch.size):
            trajectory, step = int(batch.ids.trajectory[i]), int(batch.ids.step[i])
            assert trajectory != 0 or batch.ids.generation[i] == 1
            assert np.array_equal(batch.arrays["occ_index"][i], tiny.step_record(0, trajectory, step).row["occ_index"])
            assert np.array_equal(batch.arrays["proxy"][i], tiny.slot_arrays(0, trajectory)["proxy"])


def test_reopen_continues_the_ring_and_keeps_cut_trajectories(store, tmp_path):
    writer = MemoryWriter(store, 2)
    tiny.write_trajectory(writer)
    cut = tiny.write_trajectory(writer, steps=3, end=False)  # the explorer stops here
    del writer
    reopened = MemoryStore.open(tmp_path / "memory.zarr", tiny.SCHEMA, tiny.SETTINGS)
    writer = MemoryWriter(reopened, 2)
    assert writer.next_trajectory == cut + 1
    resumed = tiny.write_trajectory(writer)
    assert resumed == cut + 1 and writer.slot is None
    table = reopened.read_commit_table(2)
    assert table[cut % K, 2:4].tolist() == [3, 0] and table[resumed % K, 2:4].tolist() == [5, 1]
    assert table[K, :2].tolist() == [5 + 3 + 5, 3]  # totals carried over the reopen
    sampler = MemorySampler(reopened, STEP, prefetch_depth=0)
    for step in range(3):
        got = sampler.read("step", 2, cut, step)
        assert np.array_equal(got.arrays["occ_index"][0], tiny.step_record(2, cut, step).row["occ_index"])
    with pytest.raises(KeyError):
        sampler.read("step", 2, cut, 3)


def test_single_reads_name_their_trajectory_by_the_slot_generation(store, monkeypatch):
    """newest_step / read_held_step_array: the seqlock of one array read, in the store's terms."""
    from memory_store import newest_step, read_held_step_array, reading

    writer = MemoryWriter(store, 0)
    first = tiny.begin(writer)                                  # slot 0, generation 1
    assert newest_step(store, 0, 0, 1) is None                  # nothing committed yet
    for step in range(3):
        writer.write_step(tiny.step_record(0, first, step))
    writer.end_trajectory()
    assert newest_step(store, 0, 0, 1) == 2
    assert newest_step(store, 0, 0, 2) is None                  # not the trajectory held
    np.testing.assert_array_equal(read_held_step_array(store, 0, 0, 1, "occ_index", 1),
                                  tiny.step_record(0, first, 1).row["occ_index"])
    for _ in range(K - 1):
        tiny.write_trajectory(writer)
    original = reading.read_step_array

    def overtaken(*args):
        value = original(*args)
        tiny.begin(writer)                                      # slot 0 reused while it was read
        return value

    monkeypatch.setattr(reading, "read_step_array", overtaken)
    assert read_held_step_array(store, 0, 0, 1, "occ_index", 1) is None
    assert newest_step(store, 0, 0, 1) is None and newest_step(store, 0, 0, 2) is None
