"""Several writer processes at once while a reader samples; a writer SIGKILLed mid-step."""

import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

from memory_store import MemorySampler, MemoryStore, MemoryWriter, SamplingKind
from memory_store.check import check_store
from tests.memory_store import memory_tiny as tiny

KINDS = {
    "window": SamplingKind("window", ("rgb", "pose"), previous=2, following=1),
    "step": SamplingKind("step", ("occ_index", "history", "proxy", "surface_xyz", "surface_step")),
}
TRAJECTORIES = 5  # > K: every writer reuses slots while the reader reads


def _writer_main(url, explorer, trajectories, pause_s):
    store = MemoryStore.open(url, tiny.SCHEMA, tiny.SETTINGS)
    writer = MemoryWriter(store, explorer, background=explorer % 2 == 1)  # both modes at once
    for _ in range(trajectories):
        trajectory = tiny.begin(writer, weights_version=explorer)
        for step in range(tiny.SETTINGS.steps_per_trajectory):
            writer.write_step(tiny.step_record(explorer, trajectory, step, weights_version=explorer))
            time.sleep(pause_s)
        writer.end_trajectory()
    writer.close()


def _assert_item_is_what_was_written(batch, i):
    explorer, trajectory = int(batch.ids.explorer_id[i]), int(batch.ids.trajectory[i])
    step = int(batch.ids.step[i])
    assert batch.ids.weights_version[i] == explorer  # every test writer uses its id as weights version
    if batch.kind == "window":
        frame = int(batch.ids.frame[i])
        for offset, f in enumerate(range(frame - 2, frame + 2)):
            want = tiny.frame_arrays(explorer, trajectory, f)
            assert batch.arrays["rgb"][i, offset].tobytes() == want["rgb"].tobytes()
            assert batch.arrays["pose"][i, offset].tobytes() == want["pose"].tobytes()
    else:
        record = tiny.step_record(explorer, trajectory, step)
        assert batch.arrays["occ_index"][i].tobytes() == record.row["occ_index"].tobytes()
        assert batch.arrays["history"][i].tobytes() == record.row["history"].tobytes()
        assert batch.arrays["proxy"][i].tobytes() == tiny.slot_arrays(explorer, trajectory)["proxy"].tobytes()
        surface = tiny.surface_as_of(explorer, trajectory, step)
        assert batch.ragged["surface_xyz"].item(i).tobytes() == surface["surface_xyz"].tobytes()


def test_four_writer_processes_and_a_sampling_reader(tmp_path):
    writers_and_a_sampling_reader(str(tmp_path / "memory.zarr"), 4)


def writers_and_a_sampling_reader(url, count, trajectories=TRAJECTORIES):
    """`count` writer processes (sync and background in turn) fill the store at url with
    `trajectories` each (> K: slots are reused while read) while this process samples it;
    every item read is what was written, nothing kept is lost."""
    store = MemoryStore.create(url, tiny.SCHEMA, tiny.SETTINGS)
    ctx = mp.get_context("spawn")
    writers = [ctx.Process(target=_writer_main, args=(url, e, trajectories, 0.01)) for e in range(count)]
    for p in writers:
        p.start()
    sampler = MemorySampler(store, KINDS, seed=3, prefetch_depth=2, batch_timeout_s=60)
    checked, explorers_seen = 0, set()
    try:
        while any(p.is_alive() for p in writers) or checked == 0:
            for kind in KINDS:
                batch = sampler.sample(kind, 6)
                for i in range(batch.size):
                    _assert_item_is_what_was_written(batch, i)
                checked += batch.size
                explorers_seen |= set(batch.ids.explorer_id.tolist())
    finally:
        sampler.close()
        for p in writers:
            p.join(timeout=60)
    assert [p.exitcode for p in writers] == [0] * count
    assert checked > 0 and explorers_seen
    report = check_store(url)
    assert report.ok, report.problems
    K, S = tiny.SETTINGS.slots_per_explorer, tiny.SETTINGS.steps_per_trajectory
    for stats in report.stats:
        assert (stats.trajectories, stats.complete_trajectories, stats.committed_steps) == (K, K, K * S)
        assert stats.inserted_steps == trajectories * S  # dropped trajectories counted too
        assert stats.newest_trajectory == trajectories - 1
    final = MemorySampler(store, KINDS, prefetch_depth=0)
    for explorer in range(count):  # nothing lost: every kept step of every explorer reads back exactly
        for trajectory in range(trajectories - K, trajectories):
            for step in range(S):
                _assert_item_is_what_was_written(final.read("step", explorer, trajectory, step), 0)


def _killable_writer(url, ready_path, steps_before_cut):
    """Writes one whole trajectory, then a second one whose step `steps_before_cut` hangs
    after its data but before its commit marker, so the parent can kill it exactly there."""
    store = MemoryStore.open(url, tiny.SCHEMA, tiny.SETTINGS)
    writer = MemoryWriter(store, 0)
    tiny.write_trajectory(writer)
    trajectory = tiny.write_trajectory(writer, steps=steps_before_cut, end=False)
    real_write_table = writer._write_table

    def hang_before_commit(table):
        if table[writer.slot, 2] == steps_before_cut + 1:  # the commit of the cut step
            open(ready_path, "w").close()
            time.sleep(600)
        real_write_table(table)

    writer._write_table = hang_before_commit
    writer.write_step(tiny.step_record(0, trajectory, steps_before_cut))


def _free_running_writer(url):
    store = MemoryStore.open(url, tiny.SCHEMA, tiny.SETTINGS)
    writer = MemoryWriter(store, 1)
    while True:
        tiny.write_trajectory(writer, weights_version=1)


def _assert_committed_intact(store, explorer):
    table = store.read_commit_table(explorer)[:-1]  # the slots' rows, not the totals
    sampler = MemorySampler(store, KINDS, prefetch_depth=0)
    for row in table:
        trajectory, committed = int(row[1]), int(row[2])
        for step in range(committed if trajectory >= 0 else 0):
            _assert_item_is_what_was_written(sampler.read("step", explorer, trajectory, step), 0)
    return table


def test_writer_killed_mid_step(tmp_path):
    writer_killed_mid_step(str(tmp_path / "memory.zarr"), tmp_path)


def writer_killed_mid_step(url, tmp_path, draws=30):
    """A writer SIGKILLed between a step's data and its commit marker: the step is invisible
    (in `draws` batches of each kind), the earlier ones intact, and a new writer continues the
    ring (tmp_path: its signal file)."""
    MemoryStore.create(url, tiny.SCHEMA, tiny.SETTINGS)
    ready = tmp_path / "ready"
    ctx = mp.get_context("spawn")
    cut_at = 3
    child = ctx.Process(target=_killable_writer, args=(url, str(ready), cut_at))
    child.start()
    deadline = time.monotonic() + 60
    while not ready.exists():
        assert child.is_alive() and time.monotonic() < deadline
        time.sleep(0.02)
    os.kill(child.pid, signal.SIGKILL)
    child.join()
    assert child.exitcode == -signal.SIGKILL

    store = MemoryStore.open(url, tiny.SCHEMA, tiny.SETTINGS)
    assert check_store(url).ok
    table = _assert_committed_intact(store, 0)
    assert table[1, 1:4].tolist() == [1, cut_at, 0]  # trajectory 1: cut step invisible, not complete
    sampler = MemorySampler(store, KINDS, prefetch_depth=0, seed=5)
    for _ in range(draws):
        batch = sampler.sample("step", 4)
        assert not np.any((batch.ids.trajectory == 1) & (batch.ids.step >= cut_at))
        window = sampler.sample("window", 4)
        assert not np.any((window.ids.trajectory == 1)
                          & (window.ids.frame + 1 > cut_at * tiny.SETTINGS.frames_per_step))
    with pytest.raises(KeyError):
        sampler.read("step", 0, 1, cut_at)

    writer = MemoryWriter(store, 0)  # reopen and continue after the crash
    assert tiny.write_trajectory(writer) == 2
    assert check_store(url).ok
    _assert_committed_intact(store, 0)


def test_writer_killed_at_a_random_moment(tmp_path):
    url = str(tmp_path / "memory.zarr")
    MemoryStore.create(url, tiny.SCHEMA, tiny.SETTINGS)
    child = mp.get_context("spawn").Process(target=_free_running_writer, args=(url,))
    child.start()
    store = MemoryStore.open(url)
    deadline = time.monotonic() + 60
    commit_table = tmp_path / "memory.zarr" / "explorer_001" / "_commit" / "zarr.json"
    while not commit_table.exists() or store.read_commit_table(1)[-1, 0] < 7:
        assert child.is_alive() and time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(float(np.random.default_rng().uniform(0.0, 0.3)))
    os.kill(child.pid, signal.SIGKILL)
    child.join()
    report = check_store(url)
    assert report.ok, report.problems
    _assert_committed_intact(store, 1)
