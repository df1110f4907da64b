"""Opening: mismatched configs and damaged stores are refused with clear messages; check_store() finds damage."""

import dataclasses

import numpy as np
import pytest
import zarr
from zarr.storage import MemoryStore as ZarrMemoryStore

from memory_store import (
    DamagedStoreError, MemorySampler, MemoryStore, MemoryWriter, NotAStoreError, SamplingKind,
    Schema, StoreMismatchError, StoreSettings,
)
from memory_store.check import check_store, main as check_main
from tests.memory_store import memory_tiny as tiny


@pytest.fixture
def path(tmp_path):
    url = tmp_path / "memory.zarr"
    store = MemoryStore.create(url, tiny.SCHEMA, tiny.SETTINGS)
    writer = MemoryWriter(store, 0)
    tiny.write_trajectory(writer)
    tiny.write_trajectory(writer, steps=2, end=False)
    return url


def test_matching_open_and_every_difference_listed(path):
    MemoryStore.open(path, tiny.SCHEMA, tiny.SETTINGS)
    settings = StoreSettings(slots_per_explorer=10, steps_per_trajectory=5, frames_per_step=4,
                             shaping={**tiny.SETTINGS.shaping, "image_size": [16, 9]})
    arrays = list(tiny.SCHEMA.arrays)
    arrays[2] = dataclasses.replace(arrays[2], dtype="float32")
    schema = Schema(version=2, arrays=tuple(arrays[:-1]))
    with pytest.raises(StoreMismatchError) as info:
        MemoryStore.open(path, schema, settings)
    message = str(info.value)
    expected = [
        "settings.slots_per_explorer: store has 3, run has 10",
        "settings.frames_per_step: store has 2, run has 4",
        "settings.shaping.image_size: store has [8, 6], run has [16, 9]",
        "schema.version: store has 1, run has 2",
        'schema.arrays.depth.dtype: store has "float16", run has "float32"',
        "schema.arrays.surface_step: store has",
    ]
    for line in expected:
        assert line in message
    assert len(info.value.differences) == len(expected)


@pytest.mark.parametrize("make, error, words", [
    (lambda p: None, NotAStoreError, "does not exist"),
    (lambda p: p.mkdir(), NotAStoreError, "no zarr group"),
    (lambda p: zarr.open_group(str(p), mode="w").attrs.update({"other": 1}), NotAStoreError, "not a memory store"),
    (lambda p: (p.mkdir(), (p / "zarr.json").write_text("{not json")), DamagedStoreError, "root metadata"),
    (lambda p: zarr.open_group(str(p), mode="w").attrs.update({"macarons_memory": {"layout_version": 1, "schema": {}}}),
     DamagedStoreError, "stamp cannot be parsed"),
])
def test_not_a_store_or_damaged_refused(tmp_path, make, error, words):
    target = tmp_path / "x.zarr"
    make(target)
    with pytest.raises(error, match=words) as info:
        MemoryStore.open(target, tiny.SCHEMA, tiny.SETTINGS)
    assert str(target) in str(info.value)
    report = check_store(target)
    assert not report.ok and words in report.problems[0]


def test_create_refuses_an_existing_store(path):
    with pytest.raises(NotAStoreError, match="already there"):
        MemoryStore.create(path, tiny.SCHEMA, tiny.SETTINGS)
    assert MemoryStore.open(path).stats()[0].trajectories == 2  # nothing lost


def test_check_passes_a_sound_store_and_cli_says_ok(path, capsys):
    report = check_store(path)
    assert report.ok, report.problems
    (stats,) = report.stats
    assert (stats.trajectories, stats.complete_trajectories, stats.committed_steps) == (2, 1, 7)
    assert stats.stored_bytes == sum(f.stat().st_size for f in (path / "explorer_000").rglob("*") if f.is_file())
    assert check_main([str(path)]) == 0
    assert "OK" in capsys.readouterr().out
    (path / "explorer_000" / "slot_00" / "rgb" / "c" / "zarr.1234.partial").write_bytes(b"xx")
    report = check_store(path)
    assert report.ok and len(report.notes) == 1 and "1 temporary '*.partial' file(s)" in report.notes[0]


def test_check_command_line(path):
    import subprocess
    import sys

    ran = subprocess.run([sys.executable, "-m", "memory_store.check", str(path)], capture_output=True, text=True,
                         timeout=120)
    assert ran.returncode == 0 and ran.stdout.strip().endswith("OK") and "Warning" not in ran.stderr
    missing = subprocess.run([sys.executable, "-m", "memory_store.check", str(path / "nope")], capture_output=True,
                             text=True, timeout=120)
    assert missing.returncode == 1 and "the path does not exist" in missing.stdout


def _chunk(path, array, *index):
    return path / "explorer_000" / "slot_00" / array / "c" / "/".join(str(i) for i in index)


def test_check_reports_a_truncated_chunk(path, capsys):
    chunk = _chunk(path, "rgb", 3, 0, 0, 0)
    chunk.write_bytes(chunk.read_bytes()[:7])
    report = check_store(path)
    assert len(report.problems) == 1 and "slot_00/rgb step 2 (frames 5..6): chunk c/3/0/0/0 fails" in report.problems[0]
    assert check_main([str(path)]) == 1


def test_check_reports_impossible_markers_and_missing_arrays(path):
    # Written through zarr: the table's chunk carries a checksum, so bytes written by hand
    # would be reported as damage instead of the markers.
    commit = zarr.open_array(str(path / "explorer_000" / "_commit"), mode="r+")
    table = commit[...]
    table[1, 2] = 99  # more committed steps than a trajectory has
    table[3, 0] = 4  # totals: fewer steps committed than the slots hold
    commit[...] = table
    (path / "explorer_000" / "slot_00" / "history" / "zarr.json").unlink()
    problems = check_store(path).problems
    assert any("totals say 4 steps committed, the slots hold" in p for p in problems)
    assert any("slot_01: committed_steps 99 outside 0..5" in p for p in problems)
    assert any("slot_00: array history missing or unreadable" in p for p in problems)


def test_writer_refuses_a_damaged_commit_table(path):
    (path / "explorer_000" / "_commit" / "zarr.json").write_text("garbage")
    with pytest.raises(DamagedStoreError, match="explorer_000 is damaged"):
        MemoryWriter(MemoryStore.open(path), 0)


def test_writer_remakes_damaged_slot_arrays_when_it_reuses_the_slot(path):
    (path / "explorer_000" / "slot_02").mkdir(exist_ok=True)
    store = MemoryStore.open(path, tiny.SCHEMA, tiny.SETTINGS)
    (path / "explorer_000" / "slot_00" / "history" / "zarr.json").write_text("garbage")
    writer = MemoryWriter(store, 0)
    tiny.write_trajectory(writer)  # trajectory 2, slot 2
    trajectory = tiny.write_trajectory(writer)  # trajectory 3 reuses slot 0
    assert check_store(path).ok
    sampler = MemorySampler(store, {"s": SamplingKind("step", ("history",))}, prefetch_depth=0)
    assert np.array_equal(sampler.read("s", 0, trajectory, 4).arrays["history"][0],
                          tiny.step_record(0, trajectory, 4).row["history"])


@pytest.mark.parametrize("kind", ["file", "zarr-memory", "fsspec-memory"])
def test_other_store_urls(tmp_path, kind):
    url = {"file": f"file://{tmp_path / 'm.zarr'}", "zarr-memory": ZarrMemoryStore(),
           "fsspec-memory": f"memory://{tmp_path.name}/m.zarr"}[kind]
    store = MemoryStore.create(url, tiny.SCHEMA, tiny.SETTINGS)
    trajectory = tiny.write_trajectory(MemoryWriter(store, 4))
    again = MemoryStore.open(url, tiny.SCHEMA, tiny.SETTINGS)
    sampler = MemorySampler(again, {"w": SamplingKind("window", ("rgb",), previous=1, following=1)}, prefetch_depth=0)
    got = sampler.read("w", 4, trajectory, 5).arrays["rgb"][0]
    assert np.array_equal(got, np.stack([tiny.frame_arrays(4, trajectory, f)["rgb"] for f in (4, 5, 6)]))
    assert check_store(url).ok


def test_open_or_create(tmp_path):
    url = tmp_path / "m.zarr"
    created = MemoryStore.open_or_create(url, tiny.SCHEMA, tiny.SETTINGS)
    tiny.write_trajectory(MemoryWriter(created, 0))
    again = MemoryStore.open_or_create(url, tiny.SCHEMA, tiny.SETTINGS)
    assert again.stats()[0].trajectories == 1
    with pytest.raises(StoreMismatchError):
        MemoryStore.open_or_create(url, tiny.SCHEMA, dataclasses.replace(tiny.SETTINGS, frames_per_step=3))
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("not a store")
    with pytest.raises(NotAStoreError):
        MemoryStore.open_or_create(tmp_path / "other", tiny.SCHEMA, tiny.SETTINGS)


def test_sampler_skips_an_explorer_whose_writer_is_still_creating_its_group(path):
    (path / "explorer_005").mkdir()
    zarr.open_group(str(path / "explorer_005"), mode="w")  # group there, commit table not yet
    sampler = MemorySampler(MemoryStore.open(path), {"s": SamplingKind("step", ("occ_index",))}, prefetch_depth=0)
    assert set(sampler.sample("s", 8).ids.explorer_id.tolist()) == {0}
