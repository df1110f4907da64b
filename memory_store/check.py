"""Walk a memory store and report everything inconsistent: check_store(url) -> CheckReport, and
its command line `python -m memory_store.check <url>` (exit status 0 when the store is sound, 1
otherwise).

Checked: the stamp; every explorer group (its metadata) and commit table (readable, shape,
values within range, trajectory ids consistent with the ring); every used slot's group
metadata and arrays (present, shapes,
chunks, dtypes as the schema says) and, for committed steps, that every chunk under their
rows is there and passes its checksum (each missing or damaged one is reported by array,
step and file), the step table names the right explorer, trajectory and step, and append
end offsets grow monotonically within capacity. metadata_problems is the part of this walk
that reads no chunk under the steps, what a launch checks before Ray starts.

Exit status 2 when the URL cannot be used at all (no library for it, endpoint unreachable,
no such bucket: nothing was checked).

The package does not import this module (memory_store/__init__.py leaves it out), so that
`python -m memory_store.check` runs it as a fresh __main__.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from zarr.core.sync import sync
from zarr.storage import LocalStore

from memory_store import layout
from memory_store.errors import MemoryStoreError, StoreAccessError
from memory_store.integrity import damage_reason
from memory_store.store import ExplorerStats, MemoryStore, StoreURL


@dataclass(frozen=True)
class CheckReport:
    """problems: one line per inconsistency (empty when the store is sound); stats per explorer;
    notes: harmless findings (e.g. temporary files left by a writer killed while writing a chunk);
    reached: False when the store's URL could not be used at all (nothing was checked)."""

    url: str
    problems: tuple[str, ...]
    stats: tuple[ExplorerStats, ...]
    notes: tuple[str, ...] = ()
    reached: bool = True

    @property
    def ok(self) -> bool:
        return not self.problems


def check_store(url: StoreURL) -> CheckReport:
    """Inspect the store at url; never raises for a damaged store, reports it instead."""
    problems: list[str] = []
    try:
        store = MemoryStore.open(url, read_only=True)
    except StoreAccessError as err:
        return CheckReport(str(url), (str(err),), (), reached=False)
    except MemoryStoreError as err:
        return CheckReport(str(url), (str(err),), ())
    settings = store.settings
    K, S = settings.slots_per_explorer, settings.steps_per_trajectory
    for explorer in store.explorer_ids():
        where = layout.explorer_name(explorer)
        try:
            table = store.read_commit_table(explorer)
        except MemoryStoreError as err:
            problems.append(str(err))
            continue
        try:
            group = store.explorer_group(explorer)
        except MemoryStoreError as err:
            problems.append(str(err))
            group = None
        for slot in range(K):
            gen, traj, committed, complete, _ = (int(v) for v in table[slot])
            here = f"{where}/{layout.slot_name(slot)}"
            if traj < 0:
                if committed or complete or gen:
                    problems.append(f"{here}: unused slot with marker {table[slot].tolist()}")
                continue
            if traj % K != slot:
                problems.append(f"{here}: holds trajectory {traj}, which belongs in slot {traj % K}")
            if not 0 <= committed <= S:
                problems.append(f"{here}: committed_steps {committed} outside 0..{S}")
                continue
            if complete not in (0, 1):
                problems.append(f"{here}: complete flag {complete}")
            if gen < 1:
                problems.append(f"{here}: generation {gen} for a used slot")
            if committed == 0:
                continue  # opened, nothing visible yet (its arrays may be half made if the writer died)
            trouble = _slot_group_problem(store, group, slot, here) if group is not None else None
            if trouble:
                problems.append(trouble)
            problems.extend(_check_slot(store, explorer, slot, traj, committed, here))
        totals, slots = table[-1], table[:-1]
        trajectories = sorted(int(t) for t in slots[:, layout.TRAJECTORY] if t >= 0)
        if trajectories and len(set(trajectories)) != len(trajectories):
            problems.append(f"{where}: trajectory ids repeat across slots {trajectories}")
        begun = int(totals[layout.TOTAL_TRAJECTORIES])
        if begun != (trajectories[-1] + 1 if trajectories else 0):
            problems.append(f"{where}: totals say {begun} trajectories begun, "
                            f"the newest slot holds {trajectories[-1:]}")
        kept = int(slots[slots[:, layout.TRAJECTORY] >= 0, layout.COMMITTED].sum())
        if int(totals[layout.TOTAL_STEPS]) < kept:
            problems.append(f"{where}: totals say {int(totals[layout.TOTAL_STEPS])} steps committed, "
                            f"the slots hold {kept}")
    try:
        stats = tuple(store.stats().values())
    except MemoryStoreError as err:
        if str(err) not in problems:  # a damaged commit table, already reported above
            problems.append(str(err))
        stats = ()
    return CheckReport(str(url), tuple(problems), stats, _leftovers(store))


def _leftovers(store: MemoryStore) -> tuple[str, ...]:
    """Temporary files of interrupted atomic writes (LocalStore writes *.partial, then renames;
    an object store's PUT leaves nothing behind when cut)."""
    if not isinstance(store.root.store, LocalStore):
        return ()
    partial = sorted(Path(store.root.store.root).rglob("*.partial"))
    if not partial:
        return ()
    return (f"{len(partial)} temporary '*.partial' file(s) of interrupted chunk writes "
            f"({sum(p.stat().st_size for p in partial)} bytes), e.g. {partial[0]}; safe to delete when no writer runs",)


def metadata_problems(store: MemoryStore) -> list[str]:
    """The metadata of everything a run reads or writes in the memory, before it starts: each
    explorer's group and commit table, and for each slot with committed steps its group, its step
    table and every array of the schema (their zarr.json, compared with the schema), one line per
    problem naming the file. No chunk under the steps is read (that is check_store's walk), so a
    launch can afford it: a damaged zarr.json was otherwise found by an actor after Ray started."""
    problems: list[str] = []
    for explorer in store.explorer_ids():
        where = layout.explorer_name(explorer)
        try:
            group = store.explorer_group(explorer)
            table = store.read_commit_table(explorer)
        except MemoryStoreError as err:
            problems.append(str(err))
            continue
        for slot in range(store.settings.slots_per_explorer):
            if table[slot, layout.TRAJECTORY] < 0 or table[slot, layout.COMMITTED] <= 0:
                continue                  # unused, or opened with nothing visible yet (check_store's rule)
            base = f"{where}/{layout.slot_name(slot)}"
            trouble = _slot_group_problem(store, group, slot, base)
            if trouble:
                problems.append(trouble)
                continue
            problems += _open_slot_arrays(store, base, base, {})
            try:
                store.open_array(f"{base}/{layout.STEPS}")
            except MemoryStoreError as err:
                problems.append(f"{base}: step table {store.location(base + '/' + layout.STEPS + '/zarr.json')} "
                                f"missing or unreadable ({err})")
    return problems


def _slot_group_problem(store: MemoryStore, group, slot: int, base: str) -> str | None:
    """The line for a slot group whose zarr.json cannot be read (its attributes say how the
    trajectory was flown), None when it opens."""
    try:
        group[layout.slot_name(slot)]             # opening it parses its zarr.json
    except Exception as err:       # a damaged zarr.json surfaces as many different errors
        return f"{base}: group metadata {store.location(base + '/zarr.json')} cannot be read ({err!r})"
    return None


def _open_slot_arrays(store: MemoryStore, base: str, here: str, arrays: dict) -> list[str]:
    """Open every array of the schema in the slot at `base` into `arrays` (name -> array);
    returns a line for each that is missing, unreadable (naming its zarr.json) or shaped
    otherwise than the schema says."""
    problems = []
    settings = store.settings
    for name, spec in layout.stored_arrays(store.schema):
        try:
            array = store.open_array(f"{base}/{name}")
        except MemoryStoreError as err:
            problems.append(f"{here}: array {name} missing or unreadable: {store.location(f'{base}/{name}/zarr.json')} "
                            f"({err})")
            continue
        shape, chunks = layout.array_shape(spec, settings), layout.array_chunks(spec, settings)
        if array.shape != shape or array.chunks != chunks or array.dtype != spec.np_dtype:
            problems.append(f"{here}/{name}: shape {array.shape} chunks {array.chunks} dtype {array.dtype}, "
                            f"schema says {shape} {chunks} {spec.dtype}")
            continue
        arrays[name] = array
    return problems


def _check_slot(store: MemoryStore, explorer: int, slot: int, traj: int, committed: int, here: str) -> list[str]:
    settings, schema = store.settings, store.schema
    base = f"{layout.explorer_name(explorer)}/{layout.slot_name(slot)}"
    arrays = {}
    specs = dict(layout.stored_arrays(schema))
    problems = _open_slot_arrays(store, base, here, arrays)
    try:
        steps_array = store.open_array(f"{base}/{layout.STEPS}")
    except MemoryStoreError as err:
        return problems + [f"{here}: step table missing or unreadable ({err})"]
    # The step table chunk by chunk (one row per step): a damaged row is reported and the
    # others still checked; append offsets need every row.
    rows = _read_chunks(steps_array, range(committed))
    problems += _chunk_problems(store, f"{base}/{layout.STEPS}", steps_array, f"{here}/{layout.STEPS}",
                                [(i, f"step {i}") for i in range(committed)], rows)
    good = [i for i, row in enumerate(rows) if not isinstance(row, BaseException)]
    steps = np.concatenate([rows[i] for i in good]) if good else np.zeros((0, steps_array.shape[1]), np.int64)
    expected = np.stack([np.full(len(good), explorer), np.full(len(good), traj), np.array(good, dtype=np.int64)],
                        axis=1)
    bad = np.array(good, dtype=np.int64)[np.any(steps[:, :3] != expected, axis=1)] if good else []
    if len(bad):
        problems.append(f"{here}: step table rows {list(bad[:5])} name another explorer/trajectory/step")
    ends = steps[:, layout.STEP_FIXED_COLUMNS:] if len(good) == committed else None
    for g, group in enumerate(schema.append_groups if ends is not None else ()):
        capacity = next(a.capacity for a in schema.of_kind("append") if a.append_group == group)
        col = ends[:, g]
        if np.any(np.diff(col) < 0) or col[0] < 0 or col[-1] > capacity:
            problems.append(f"{here}: append group {group} end offsets not monotone within 0..{capacity}: "
                            f"{col.tolist()[:8]}...")
    if ends is None and schema.append_groups:
        problems.append(f"{here}: append arrays not checked (their end offsets are in the damaged step table)")
    for name, array in arrays.items():
        spec = specs[name]
        if spec.kind == "append" and ends is None:
            continue
        column = ends[:, schema.append_groups.index(spec.append_group)] if spec.kind == "append" else None
        chunks = _committed_chunks(spec, settings, committed, array, column)
        values = _read_chunks(array, [i for i, _ in chunks])
        problems += _chunk_problems(store, f"{base}/{name}", array, f"{here}/{name}", chunks, values)
    return problems


def _committed_chunks(spec, settings, committed: int, array, ends) -> list[tuple[int, str]]:
    """(chunk index along rows, what it holds) of every chunk under the slot's committed rows;
    ends: the append group's end offset after each committed step (append arrays)."""
    n = settings.frames_per_step
    if spec.kind == "frame":  # chunk 0 ends with frame 0, chunk s + 1 holds step s's frames
        return [(0, "frame 0")] + [(s + 1, f"step {s} (frames {s * n + 1}..{(s + 1) * n})") for s in range(committed)]
    if spec.kind == "step":
        return [(s, f"step {s}") for s in range(committed)]
    rows = array.chunks[0]
    if spec.kind == "slot":
        count = -(-array.shape[0] // rows)
        return [(i, "slot data" if count == 1
                 else f"slot data rows {i * rows}..{min((i + 1) * rows, array.shape[0]) - 1}")
                for i in range(count)]
    end = int(min(max(ends[-1], 0), spec.capacity))
    out = []
    for i in range(-(-end // rows)):
        lo, hi = i * rows, min((i + 1) * rows, end)
        first, last = (int(np.searchsorted(ends, r, side="right")) for r in (lo, hi - 1))
        steps = f"step {first}" if first == last else f"steps {first}..{last}"
        out.append((i, f"{steps} (rows {lo}..{hi - 1})"))
    return out


def _read_chunks(array, indices) -> list:
    """Each chunk (along rows) read and verified on its own, concurrently: its rows, or the
    error reading it raised (missing, fails its checksum, does not decode)."""
    rows = array.chunks[0]

    async def one(i):
        try:
            return await array._async_array.getitem(slice(i * rows, min((i + 1) * rows, array.shape[0])))
        except Exception as err:  # a damaged store is reported, never raised
            return err

    async def every():
        return await asyncio.gather(*(one(i) for i in indices))

    return list(sync(every())) if indices else []


def _chunk_problems(store: MemoryStore, path: str, array, here: str, chunks, values) -> list[str]:
    out = []
    for (i, label), value in zip(chunks, values):
        if isinstance(value, BaseException):
            key = array.metadata.encode_chunk_key((i,) + (0,) * (array.ndim - 1))
            out.append(f"{here} {label}: {damage_reason(value, key)} (file {store.location(f'{path}/{key}')})")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m memory_store.check",
                                     description="Walk a memory store and report everything inconsistent.")
    parser.add_argument("url", help="path or zarr store URL of the memory store")
    args = parser.parse_args(argv)
    report = check_store(args.url)
    for s in report.stats:
        print(f"explorer {s.explorer_id:3d}: {s.trajectories} trajectories ({s.complete_trajectories} complete), "
              f"{s.committed_steps} committed steps, {s.stored_bytes / 1e6:.1f} MB")
    for line in report.notes:
        print(f"note: {line}")
    for line in report.problems:
        print(f"PROBLEM: {line}")
    print("OK" if report.ok else f"{len(report.problems)} problem(s)")
    if not report.reached:
        return 2
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
