"""Every array kind written by the writer comes back byte-equal; bad records write nothing."""

import numpy as np
import pytest

from memory_store import (
    MemorySampler, MemoryStore, MemoryWriter, RecordError, SamplingKind, WriterStateError, read_frames,
)
from memory_store.integrity import MissingChunkError
from tests.memory_store import memory_tiny as tiny

KINDS = {
    "window": SamplingKind("window", ("rgb", "depth", "pose"), previous=2, following=1),
    "step": SamplingKind("step", ("proxy", "occ_index", "occ_value", "history", "depth",
                                  "surface_xyz", "surface_step")),
}


@pytest.fixture
def store(tmp_path):
    return MemoryStore.create(tmp_path / "memory.zarr", tiny.SCHEMA, tiny.SETTINGS)


@pytest.mark.parametrize("background", [False, True])
def test_every_array_kind_round_trips(store, background):
    writer = MemoryWriter(store, explorer_id=7, background=background)
    trajectory = tiny.write_trajectory(writer, weights_version=3)
    writer.close()
    sampler = MemorySampler(store, KINDS, prefetch_depth=0)
    S, n = tiny.SETTINGS.steps_per_trajectory, tiny.SETTINGS.frames_per_step
    for step in range(S):
        batch = sampler.read("step", 7, trajectory, step)
        record = tiny.step_record(7, trajectory, step)
        assert batch.ids.step.tolist() == [step] and batch.ids.weights_version.tolist() == [3]
        assert batch.ids.explorer_id.tolist() == [7] and batch.ids.trajectory.tolist() == [trajectory]
        for name in ("occ_index", "occ_value", "history"):
            assert batch.arrays[name][0].tobytes() == record.row[name].tobytes()
        assert batch.arrays["proxy"][0].tobytes() == tiny.slot_arrays(7, trajectory)["proxy"].tobytes()
        assert batch.arrays["depth"][0].tobytes() == record.frames["depth"].tobytes()
        expected = tiny.surface_as_of(7, trajectory, step)
        for name in ("surface_xyz", "surface_step"):
            assert batch.ragged[name].item(0).tobytes() == expected[name].tobytes()
    for target in range(2, S * n):
        batch = sampler.read("window", 7, trajectory, target)
        assert batch.ids.frame.tolist() == [target]
        assert batch.ids.step.tolist() == [(target - 1) // n]
        for offset, frame in enumerate(range(target - 2, target + 2)):
            want = tiny.frame_arrays(7, trajectory, frame)
            for name in ("rgb", "depth", "pose"):
                assert batch.arrays[name][0, offset].tobytes() == want[name].tobytes(), (name, frame)
    with pytest.raises(KeyError):
        sampler.read("window", 7, trajectory, S * n)  # its next frame does not exist


def test_same_kind_casts_stored_wrong_kinds_refused(store):
    writer = MemoryWriter(store, 0)
    trajectory = tiny.begin(writer)
    record = tiny.step_record(0, trajectory, 0)
    frames = dict(record.frames, depth=record.frames["depth"].astype(np.float32))
    writer.write_step(type(record)(**{**record.__dict__, "frames": frames}))
    stored = read_frames(store, 0, 0, "depth", 1, 3)
    assert stored.dtype == np.float16 and np.array_equal(stored, record.frames["depth"])
    bad = dict(record.frames, rgb=record.frames["rgb"].astype(np.float32))
    with pytest.raises(RecordError, match="'rgb'.*float32"):
        writer.write_step(type(record)(**{**tiny.step_record(0, trajectory, 1).__dict__, "frames": bad}))


def test_bad_record_writes_nothing(store):
    writer = MemoryWriter(store, 0)
    trajectory = tiny.begin(writer)
    writer.write_step(tiny.step_record(0, trajectory, 0))
    good = tiny.step_record(0, trajectory, 1)
    cases = [
        ({"row": {**good.row, "occ_index": good.row["occ_index"][:5]}}, "occ_index.*shape"),
        ({"frames": {k: v for k, v in good.frames.items() if k != "pose"}}, "missing arrays \\['pose'\\]"),
        ({"append": {**good.append, "surface_step": good.append["surface_step"][:0]}}, "row counts"),
        ({"append": {"surface_xyz": np.zeros((300, 3)), "surface_step": np.zeros(300, np.int16)}}, "capacity is 200"),
    ]
    for change, message in cases:
        changed = {**good.__dict__, **change,
                   "frames": {**good.frames, "rgb": good.frames["rgb"] + 1, **change.get("frames", {})}}
        if "frames" in change:
            changed["frames"] = change["frames"]
        with pytest.raises(RecordError, match=message):
            writer.write_step(type(good)(**changed))
        assert writer.committed_steps == 1
        with pytest.raises(MissingChunkError):  # step 1's frames: no chunk written at all
            read_frames(store, 0, 0, "rgb", 3, 5)
    with pytest.raises(WriterStateError, match="expects"):
        writer.write_step(tiny.step_record(0, trajectory, 2))
    writer.write_step(good)
    assert writer.committed_steps == 2


def test_writer_call_order_enforced(store):
    writer = MemoryWriter(store, 1)
    with pytest.raises(WriterStateError):
        writer.write_step(tiny.step_record(1, 0, 0))
    with pytest.raises(WriterStateError):
        writer.end_trajectory()
    trajectory = tiny.write_trajectory(writer)
    with pytest.raises(WriterStateError):
        writer.write_step(tiny.step_record(1, trajectory, 0))


def test_a_failed_store_stops_the_writer_and_a_new_one_resumes(store, monkeypatch):
    import memory_store.writer as writer_module

    writer = MemoryWriter(store, 0)
    trajectory = tiny.begin(writer)
    writer.write_step(tiny.step_record(0, trajectory, 0))
    real = writer_module._write_all
    monkeypatch.setattr(writer_module, "_write_all", lambda writes: (_ for _ in ()).throw(OSError("disk full")))
    with pytest.raises(OSError):
        writer.write_step(tiny.step_record(0, trajectory, 1))
    monkeypatch.setattr(writer_module, "_write_all", real)
    with pytest.raises(OSError):  # no step 2 committed over the missing step 1
        writer.write_step(tiny.step_record(0, trajectory, 1))
    assert store.read_commit_table(0)[0, 2] == 1
    resumed = MemoryWriter(store, 0)
    assert tiny.write_trajectory(resumed) == trajectory + 1


def test_background_writer_copies_records_and_reports_storage_errors(store, monkeypatch):
    import memory_store.writer as writer_module

    writer = MemoryWriter(store, 0, background=True)
    trajectory = tiny.begin(writer)
    record = tiny.step_record(0, trajectory, 0)
    expected = record.frames["rgb"].copy()
    writer.write_step(record)
    record.frames["rgb"][...] = 0  # the caller reuses its buffers at once
    writer.flush()
    assert np.array_equal(read_frames(store, 0, 0, "rgb", 1, 3), expected)

    real = writer_module._write_all
    def failing(writes):
        if any(selection == 1 for _, selection, _ in writes):  # step 1's row writes
            raise OSError("disk full")
        real(writes)
    monkeypatch.setattr(writer_module, "_write_all", failing)
    writer.write_step(tiny.step_record(0, trajectory, 1))  # accepted, fails in the thread
    with pytest.raises(OSError, match="disk full"):
        writer.flush()
    with pytest.raises(OSError, match="disk full"):
        writer.write_step(tiny.step_record(0, trajectory, 2))
    assert store.read_commit_table(0)[0, 2] == 1  # the failed step was never committed
    with pytest.raises(OSError):
        writer.close()
