"""A damaged memory: every missing or altered chunk under committed rows is reported by the
check (array, step, file; exit status 1) and refused by the sampler (skipped, counted, logged
once), never read back as zeros; a damaged commit table is an error naming its file."""

import logging
import subprocess
import sys

import numpy as np
import pytest

from memory_store import (
    DamagedStoreError, MemorySampler, MemoryStore, MemoryWriter, SamplingKind, StepArrays, StoreMismatchError,
    TrajectoryMeta, layout,
)
from memory_store.check import check_store, main as check_main
from memory_store.schema import LAYOUT_VERSION
from tests.memory_store import memory_tiny as tiny

S, n = tiny.SETTINGS.steps_per_trajectory, tiny.SETTINGS.frames_per_step
SURFACE_CHUNK = 16  # chunk_rows of tiny's surface arrays
KINDS = {"window": SamplingKind("window", ("rgb",), previous=1, following=1),
         "step": SamplingKind("step", ("rgb", "surface_xyz"))}


@pytest.fixture
def path(tmp_path):
    """Explorer 0: trajectory 0 (5 steps, slot 0), then trajectory 1 (2 steps, slot 1, the newest)."""
    url = tmp_path / "memory.zarr"
    writer = MemoryWriter(MemoryStore.create(url, tiny.SCHEMA, tiny.SETTINGS), 0)
    tiny.write_trajectory(writer)
    tiny.write_trajectory(writer, steps=2, end=False)
    return url


def _chunk(path, slot, array, *index):
    return path / "explorer_000" / layout.slot_name(slot) / array / "c" / "/".join(str(i) for i in index)


def _delete(chunk):
    chunk.unlink()


def _flip_a_byte(chunk):
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x10
    chunk.write_bytes(bytes(data))


def _surface_ends(trajectory):
    return np.cumsum([tiny.appended_rows(0, trajectory, s) for s in range(S)])


def _surface_case():
    """Trajectory 0's second surface chunk (rows 16..31): the steps whose rows lie in it, and the
    steps whose cloud as of them (rows[:end]) reaches into it, from tiny's row counts."""
    ends = _surface_ends(0)
    begins = np.concatenate([[0], ends[:-1]])
    lo, hi = SURFACE_CHUNK, min(2 * SURFACE_CHUNK, int(ends[-1]))
    assert ends[-1] > SURFACE_CHUNK, "tiny trajectory 0 must fill more than one surface chunk"
    holding = [s for s in range(S) if begins[s] < hi and ends[s] > lo]
    label = f"steps {holding[0]}..{holding[-1]} (rows {lo}..{hi - 1})"
    return label, {("step", s) for s in range(S) if ends[s] > lo}


SURFACE_LABEL, SURFACE_REFUSED = _surface_case()
# Frames 5 and 6 (step 2) of trajectory 0 are rgb chunk 3: the windows whose frames f-1..f+1
# include them, and step 2 itself.
RGB_REFUSED = {("window", f) for f in range(1, S * n) if {f - 1, f, f + 1} & {5, 6}} | {("step", 2)}
CASES = {
    "rgb chunk deleted": ("rgb", (3, 0, 0, 0), _delete, "is missing", "rgb step 2 (frames 5..6)", RGB_REFUSED),
    "rgb chunk with a flipped byte": ("rgb", (3, 0, 0, 0), _flip_a_byte, "fails its crc32c checksum",
                                      "rgb step 2 (frames 5..6)", RGB_REFUSED),
    "surface_xyz chunk deleted": ("surface_xyz", (1, 0), _delete, "is missing", f"surface_xyz {SURFACE_LABEL}",
                                  SURFACE_REFUSED),
}


@pytest.mark.parametrize("case", CASES)
def test_check_reports_the_damaged_chunk_by_array_step_and_file(path, case, capsys):
    array, index, damage, words, where, _ = CASES[case]
    chunk = _chunk(path, 0, array, *index)
    damage(chunk)
    report = check_store(path)
    key = "c/" + "/".join(str(i) for i in index)
    assert report.problems == (f"explorer_000/slot_00/{where}: chunk {key} {words}"
                               f"{' (altered or truncated)' if 'checksum' in words else ''} (file {chunk})",)
    assert check_main([str(path)]) == 1
    out = capsys.readouterr().out
    assert f"PROBLEM: explorer_000/slot_00/{where}" in out and out.strip().endswith("1 problem(s)")


def _expected(kind, trajectory, index):
    """What an intact item holds, computed from tiny's generators, not read from the store."""
    if kind == "window":
        return {"rgb": np.stack([tiny.frame_arrays(0, trajectory, f)["rgb"] for f in (index - 1, index, index + 1)])}
    frames = [tiny.frame_arrays(0, trajectory, f)["rgb"] for f in range(index * n + 1, (index + 1) * n + 1)]
    return {"rgb": np.stack(frames), "surface_xyz": tiny.surface_as_of(0, trajectory, index)["surface_xyz"]}


@pytest.mark.parametrize("case", CASES)
def test_the_sampler_skips_damaged_items_counts_and_logs_them(path, case, caplog):
    array, index, damage, _, _, refused = CASES[case]
    damage(_chunk(path, 0, array, *index))
    sampler = MemorySampler(MemoryStore.open(path), KINDS, seed=3, prefetch_depth=0)
    caplog.set_level(logging.WARNING, logger="memory_store.sampler")
    seen = set()
    for kind in KINDS:
        for _ in range(40):
            batch = sampler.sample(kind, 8)
            assert batch.size == 1 + 8          # the newest (trajectory 1, intact) plus every uniform draw
            index_of = batch.ids.frame if kind == "window" else batch.ids.step
            for i, (trajectory, at) in enumerate(zip(batch.ids.trajectory.tolist(), index_of.tolist())):
                assert trajectory == 1 or (kind, at) not in refused, f"damaged item {kind} {at} in a batch"
                seen.add((trajectory, kind, at))
                for name, want in _expected(kind, trajectory, at).items():
                    got = batch.arrays[name][i] if name in batch.arrays else batch.ragged[name].item(i)
                    np.testing.assert_array_equal(got, want)
    for kind in KINDS:  # intact items of the damaged trajectory are still drawn and kept
        assert any(t == 0 and k == kind for t, k, _ in seen)
    named = {(item.kind, item.frame if item.kind == "window" else item.step) for item in sampler.refused.items}
    assert named == refused
    assert all((item.explorer_id, item.trajectory, item.slot) == (0, 0, 0) for item in sampler.refused.items)
    assert sampler.refused.refusals >= len(refused)
    summary = sampler.refused.summary()
    assert summary["items"] == len(refused) and summary["refusals"] == sampler.refused.refusals
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == len(refused)       # each damaged item logged once, however often drawn
    steps = {at if kind == "step" else (at - 1) // n for kind, at in refused}
    assert {int(w.split(" step ")[1].split()[0]) for w in warnings} == steps
    assert all("explorer 0 trajectory 0" in w and array in w for w in warnings)
    kind, at = sorted(refused)[0]
    with pytest.raises(DamagedStoreError, match=array):
        sampler.read(kind, 0, 0, at)


def test_the_sampler_counts_the_items_it_accepted_beside_those_it_refused(path):
    """The share of draws refused (what a run checks against learner.max_refused_share) needs
    the reads that were kept: every uniform draw delivered, and each explorer's newest item once
    per kind (it is kept and served again while its slot is unchanged; nothing writes here)."""
    array, index, damage, _, _, _ = CASES[sorted(CASES)[0]]
    damage(_chunk(path, 0, array, *index))
    sampler = MemorySampler(MemoryStore.open(path), KINDS, seed=5, prefetch_depth=0)
    batches, draws = 25, 6
    for kind in KINDS:
        for _ in range(batches):
            assert sampler.sample(kind, draws).size == 1 + draws
    summary = sampler.refused.summary()
    assert summary["accepted"] == len(KINDS) * (batches * draws + 1)
    assert summary["refusals"] == sampler.refused.refusals > 0 and sampler.discarded_reads == 0


@pytest.mark.parametrize("damaged", ["slot_00/rgb/zarr.json", "slot_01/zarr.json", "slot_00/_steps/zarr.json"])
def test_the_metadata_walk_names_each_damaged_zarr_json(path, damaged):
    """What a launch checks before Ray starts (issue 26, item 6): every zarr.json of the groups and
    arrays a run reads, without reading a chunk."""
    from memory_store.check import metadata_problems

    assert metadata_problems(MemoryStore.open(path, read_only=True)) == []
    file = path / "explorer_000" / damaged
    file.write_bytes(file.read_bytes()[:50])                  # as `truncate -s 50` leaves it
    problems = metadata_problems(MemoryStore.open(path, read_only=True))
    assert len(problems) == 1 and str(file) in problems[0], problems
    assert check_store(path).problems                          # the full walk finds it too


def test_a_damaged_newest_item_leaves_its_explorer_out_of_the_batch(path):
    # Trajectory 1's step 1 (its newest) loses its rgb frames: no newest item of explorer 0.
    _delete(_chunk(path, 1, "rgb", 2, 0, 0, 0))
    sampler = MemorySampler(MemoryStore.open(path), {"step": KINDS["step"]}, seed=0, prefetch_depth=2)
    try:
        for _ in range(5):
            batch = sampler.sample("step", 4)
            assert batch.size == 4 and not batch.ids.newest.any()
            assert not np.any((batch.ids.trajectory == 1) & (batch.ids.step == 1))
    finally:
        sampler.close()
    assert [(i.trajectory, i.step) for i in sampler.refused.items] == [(1, 1)]
    assert sampler.refused.refusals >= 5


def test_a_truncated_commit_table_is_an_error_naming_its_file(path):
    table = path / "explorer_000" / "_commit" / "c" / "0" / "0"
    table.write_bytes(table.read_bytes()[:40])
    report = check_store(path)
    assert len(report.problems) == 1
    assert "explorer_000/_commit cannot be read" in report.problems[0] and str(table) in report.problems[0]
    ran = subprocess.run([sys.executable, "-m", "memory_store.check", str(path)], capture_output=True, text=True,
                         timeout=120)
    assert ran.returncode == 1 and "Traceback" not in ran.stderr and str(table) in ran.stdout
    for prefetch in (0, 2):
        sampler = MemorySampler(MemoryStore.open(path), KINDS, prefetch_depth=prefetch, batch_timeout_s=5)
        try:
            with pytest.raises(DamagedStoreError, match=str(table)):
                sampler.sample("step", 2)
        finally:
            sampler.close()
    with pytest.raises(DamagedStoreError, match=str(table)):
        MemoryWriter(MemoryStore.open(path), 0)


def test_chunks_of_zeros_are_stored_so_a_lost_one_is_seen(tmp_path):
    # zarr leaves out chunks that are all fill value unless told otherwise: a lost chunk of zeros
    # could not be told from one never written.
    store = MemoryStore.create(tmp_path / "m.zarr", tiny.SCHEMA, tiny.SETTINGS)
    writer = MemoryWriter(store, 0)
    zeros = lambda specs, lead=(): {s.name: np.zeros((*lead, *s.row_shape), s.dtype) for s in specs}  # noqa: E731
    writer.begin_trajectory(TrajectoryMeta(0, "scene", 0, 0), zeros(tiny.SCHEMA.of_kind("slot")),
                            zeros(tiny.SCHEMA.of_kind("frame")))
    writer.write_step(StepArrays(0, 0, 0, 0, frames=zeros(tiny.SCHEMA.of_kind("frame"), (n,)),
                                 row=zeros(tiny.SCHEMA.of_kind("step")), append=tiny.step_record(0, 0, 0).append))
    slot = tmp_path / "m.zarr" / "explorer_000" / "slot_00"
    for name in ("rgb", "depth", "pose", "occ_index", "proxy", "_steps"):
        assert any((slot / name / "c").rglob("*")), name
    assert check_store(tmp_path / "m.zarr").ok
    _delete(_chunk(tmp_path / "m.zarr", 0, "depth", 1, 0, 0))
    assert [p for p in check_store(tmp_path / "m.zarr").problems if "depth step 0 (frames 1..2)" in p]


def test_a_store_of_the_layout_without_checksums_is_refused_with_what_differs(path):
    # Layout 2 stored no checksums and left out chunks of zeros: none of the above holds there.
    assert LAYOUT_VERSION == 3
    store = MemoryStore.open(path)
    store.root.attrs[layout.STAMP_KEY] = dict(store.root.attrs[layout.STAMP_KEY], layout_version=2)
    with pytest.raises(StoreMismatchError, match="layout_version: store has 2, this code writes 3"):
        MemoryStore.open(path, tiny.SCHEMA, tiny.SETTINGS)
