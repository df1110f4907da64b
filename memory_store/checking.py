"""Walk a memory store and report everything inconsistent (CLI: `python -m memory_store.check <url>`).

Checked: the stamp; every explorer group's commit table (shape, values within range,
trajectory ids consistent with the ring); every used slot's arrays (present, shapes,
dtypes as the schema says) and, for committed steps, that every chunk decodes, the step
table names the right explorer, trajectory and step, and append end offsets grow
monotonically within capacity.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from zarr.storage import LocalStore

from memory_store import layout
from memory_store.errors import MemoryStoreError
from memory_store.store import ExplorerStats, MemoryStore, StoreURL


@dataclass(frozen=True)
class CheckReport:
    """problems: one line per inconsistency (empty when the store is sound); stats per explorer;
    notes: harmless findings (e.g. temporary files left by a writer killed while writing a chunk)."""

    url: str
    problems: tuple[str, ...]
    stats: tuple[ExplorerStats, ...]
    notes: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.problems


def check(url: StoreURL) -> CheckReport:
    """Inspect the store at url; never raises for a damaged store, reports it instead."""
    problems: list[str] = []
    try:
        store = MemoryStore.open(url, read_only=True)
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
            problems.extend(_check_slot(store, explorer, slot, traj, committed, here))
        totals, slots = table[-1], table[:-1]
        trajectories = sorted(int(t) for t in slots[:, layout.TRAJECTORY] if t >= 0)
        if trajectories and len(set(trajectories)) != len(trajectories):
            problems.append(f"{where}: trajectory ids repeat across slots {trajectories}")
        begun = int(totals[layout.TOTAL_TRAJECTORIES])
        if begun != (trajectories[-1] + 1 if trajectories else 0):
            problems.append(f"{where}: totals say {begun} trajectories begun, the newest slot holds {trajectories[-1:]}")
        kept = int(slots[slots[:, layout.TRAJECTORY] >= 0, layout.COMMITTED].sum())
        if int(totals[layout.TOTAL_STEPS]) < kept:
            problems.append(f"{where}: totals say {int(totals[layout.TOTAL_STEPS])} steps committed, the slots hold {kept}")
    try:
        stats = tuple(store.stats().values())
    except MemoryStoreError as err:
        problems.append(str(err))
        stats = ()
    return CheckReport(str(url), tuple(problems), stats, _leftovers(store))


def _leftovers(store: MemoryStore) -> tuple[str, ...]:
    """Temporary files of interrupted atomic writes (LocalStore writes *.partial, then renames)."""
    if not isinstance(store.root.store, LocalStore):
        return ()
    partial = sorted(Path(store.root.store.root).rglob("*.partial"))
    if not partial:
        return ()
    return (f"{len(partial)} temporary '*.partial' file(s) of interrupted chunk writes "
            f"({sum(p.stat().st_size for p in partial)} bytes), e.g. {partial[0]}; safe to delete when no writer runs",)


def _check_slot(store: MemoryStore, explorer: int, slot: int, traj: int, committed: int, here: str) -> list[str]:
    problems: list[str] = []
    settings, schema = store.settings, store.schema
    n = settings.frames_per_step
    base = f"{layout.explorer_name(explorer)}/{layout.slot_name(slot)}"
    arrays = {}
    specs = dict(layout.stored_arrays(schema))
    for name, spec in specs.items():
        try:
            array = store.open_array(f"{base}/{name}")
        except MemoryStoreError as err:
            problems.append(f"{here}: array {name} missing or unreadable ({err})")
            continue
        shape = layout.array_shape(spec, settings)
        if array.shape != shape or array.dtype != spec.np_dtype:
            problems.append(f"{here}/{name}: shape {array.shape} dtype {array.dtype}, schema says {shape} {spec.dtype}")
            continue
        arrays[name] = array
    try:
        steps = store.open_array(f"{base}/{layout.STEPS}")[:committed]
    except Exception as err:
        return problems + [f"{here}: step table unreadable ({err})"]
    if committed == 0:
        return problems
    expected = np.stack([np.full(committed, explorer), np.full(committed, traj), np.arange(committed)], axis=1)
    bad = np.nonzero(np.any(steps[:, :3] != expected, axis=1))[0]
    if bad.size:
        problems.append(f"{here}: step table rows {bad[:5].tolist()} name another explorer/trajectory/step")
    ends = steps[:, layout.STEP_FIXED_COLUMNS:]
    for g, group in enumerate(schema.append_groups):
        capacity = next(a.capacity for a in schema.of_kind("append") if a.append_group == group)
        col = ends[:, g]
        if np.any(np.diff(col) < 0) or col[0] < 0 or col[-1] > capacity:
            problems.append(f"{here}: append group {group} end offsets not monotone within 0..{capacity}: {col.tolist()[:8]}...")
    last_frame = committed * n
    for name, array in arrays.items():
        spec = specs[name]
        stop = {"slot": None, "frame": layout.frame_row(settings, last_frame) + 1, "step": committed}.get(spec.kind)
        if spec.kind == "append":
            group = schema.append_groups.index(spec.append_group)
            stop = int(min(max(ends[-1, group], 0), spec.capacity))
        try:
            array[...] if stop is None else array[:stop]
        except Exception as err:
            problems.append(f"{here}/{name}: committed chunks do not decode ({err!r})")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m memory_store.check", description=__doc__.splitlines()[0])
    parser.add_argument("url", help="path or zarr store URL of the memory store")
    args = parser.parse_args(argv)
    report = check(args.url)
    for s in report.stats:
        print(f"explorer {s.explorer_id:3d}: {s.trajectories} trajectories ({s.complete_trajectories} complete), "
              f"{s.committed_steps} committed steps, {s.stored_bytes / 1e6:.1f} MB")
    for line in report.notes:
        print(f"note: {line}")
    for line in report.problems:
        print(f"PROBLEM: {line}")
    print("OK" if report.ok else f"{len(report.problems)} problem(s)")
    return 0 if report.ok else 1
