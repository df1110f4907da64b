"""Named reads of one committed step, for tools, checks and single-array lookups (the
learner's batches go through MemorySampler). They hide the layout: frames chunked per step,
packs, append offsets. read_step and read_step_array take no seqlock; a reader that races a
writer names the trajectory it means by the slot's generation (a memory_store.BatchIds
entry's) and reads through newest_step and read_held_step_array, which check it against the
commit table (learner.replay.newest_occupancy_targets does). A chunk missing or failing its
checksum raises (memory_store.integrity), never reads as zeros."""

from __future__ import annotations

import numpy as np

from memory_store import layout
from memory_store.errors import DamagedStoreError
from memory_store.integrity import DAMAGE_ERRORS, damage_reason
from memory_store.records import StepArrays
from memory_store.store import MemoryStore


def _prefix(explorer_id: int, slot: int) -> str:
    return f"{layout.explorer_name(explorer_id)}/{layout.slot_name(slot)}"


def _read(store: MemoryStore, path: str, selection) -> np.ndarray:
    """array[selection] of the array at path; a damaged chunk raises DamagedStoreError naming
    the array (a missing one, MissingChunkError, its key)."""
    array = store.reading_array(path)
    try:
        return array[selection]
    except DamagedStoreError:
        raise
    except DAMAGE_ERRORS as err:
        raise DamagedStoreError(f"memory store at {store.url} is damaged: {path}: {damage_reason(err)}") from err


def read_step_array(store: MemoryStore, explorer_id: int, slot: int, name: str, step: int) -> np.ndarray:
    """The row_shape value of step array `name` at `step` (packed or not)."""
    spec = store.schema[name]
    if spec.kind != "step":
        raise ValueError(f"read_step_array reads arrays of kind 'step', {name!r} is {spec.kind!r}")
    prefix = _prefix(explorer_id, slot)
    if not spec.pack:
        return _read(store, f"{prefix}/{name}", step)
    packed = _read(store, f"{prefix}/{layout.pack_name(spec.pack)}", step)
    return layout.unpack_rows(store.schema, spec.pack, packed)[name]


def newest_step(store: MemoryStore, explorer_id: int, slot: int, generation: int) -> int | None:
    """The newest committed step of the trajectory in a slot, while the slot still holds
    trajectory generation `generation`; None once it was reused (or holds no committed step)."""
    row = store.read_commit_table(explorer_id)[slot]
    if int(row[layout.GENERATION]) != int(generation) or int(row[layout.COMMITTED]) == 0:
        return None
    return int(row[layout.COMMITTED]) - 1


def read_held_step_array(store: MemoryStore, explorer_id: int, slot: int, generation: int, name: str,
                         step: int) -> np.ndarray | None:
    """read_step_array of a committed step (newest_step tells which are) of the trajectory of
    generation `generation`, or None when the slot was reused while reading: the generation is
    bumped before a new trajectory writes, so a value read while it stayed is that trajectory's
    (a seqlock). A damaged chunk raises DamagedStoreError."""
    value = read_step_array(store, explorer_id, slot, name, step)
    return value if still_held(store, explorer_id, slot, generation) else None


def still_held(store: MemoryStore, explorer_id: int, slot: int, generation: int) -> bool:
    """Whether the slot still holds trajectory generation `generation`: values read before
    this returns True are that trajectory's (the generation is bumped before a new trajectory
    writes; the seqlock of read_held_step_array)."""
    return int(store.read_commit_table(explorer_id)[slot, layout.GENERATION]) == int(generation)


def read_rows(store: MemoryStore, explorer_id: int, slot: int, names: tuple[str, ...],
              step: int) -> dict[str, np.ndarray]:
    """The rows of append arrays `names` as of committed step `step` (everything steps 0 .. step
    appended, in stored order); packed members are unpacked. No seqlock: a reader racing a
    writer checks still_held after reading."""
    schema, prefix = store.schema, _prefix(explorer_id, slot)
    steps_row = _read(store, f"{prefix}/{layout.STEPS}", step)
    out: dict[str, np.ndarray] = {}
    for name in names:
        spec = schema[name]
        if spec.kind != "append":
            raise ValueError(f"read_rows reads arrays of kind 'append', {name!r} is {spec.kind!r}")
        if name in out:
            continue
        rows = slice(0, int(steps_row[layout.append_end_column(schema, spec)]))
        if spec.pack:
            packed = _read(store, f"{prefix}/{layout.pack_name(spec.pack)}", rows)
            out.update({m: v for m, v in layout.unpack_rows(schema, spec.pack, packed).items() if m in names})
        else:
            out[name] = _read(store, f"{prefix}/{name}", rows)
    return out


def read_slot_array(store: MemoryStore, explorer_id: int, slot: int, name: str) -> np.ndarray:
    """Slot array `name` (no seqlock: check still_held after reading)."""
    if store.schema[name].kind != "slot":
        raise ValueError(f"read_slot_array reads arrays of kind 'slot', {name!r} is not one")
    return _read(store, f"{_prefix(explorer_id, slot)}/{name}", ...)


def read_step(store: MemoryStore, explorer_id: int, slot: int, step: int) -> StepArrays:
    """A committed step as the record that wrote it: its n frames, its step rows and the rows
    it appended (IndexError if the step is not committed)."""
    schema, settings = store.schema, store.settings
    prefix = _prefix(explorer_id, slot)
    committed = int(store.read_commit_table(explorer_id)[slot, layout.COMMITTED])
    if not 0 <= step < committed:
        raise IndexError(f"{prefix}: step {step} is not committed ({committed} steps are)")
    # This step's row and the previous one's (where its appended rows begin); the rows of
    # steps not committed have no chunk to read.
    steps = _read(store, f"{prefix}/{layout.STEPS}", slice(max(step - 1, 0), step + 1))
    ids = steps[-1, :layout.STEP_FIXED_COLUMNS]
    n = settings.frames_per_step
    frames = layout.frame_rows(settings, step * n + 1, (step + 1) * n + 1)

    def rows_of(spec) -> slice:
        column = layout.append_end_column(schema, spec)
        return slice(int(steps[0, column]) if step else 0, int(steps[-1, column]))

    values: dict[str, dict[str, np.ndarray]] = {"frame": {}, "step": {}, "append": {}}
    for spec in schema.arrays:
        if spec.kind in ("frame", "step", "append") and not spec.pack:
            selection = frames if spec.kind == "frame" else step if spec.kind == "step" else rows_of(spec)
            values[spec.kind][spec.name] = _read(store, f"{prefix}/{spec.name}", selection)
    for pack, members in schema.packs.items():
        selection = step if members[0].kind == "step" else rows_of(members[0])
        packed = _read(store, f"{prefix}/{layout.pack_name(pack)}", selection)
        values[members[0].kind].update(layout.unpack_rows(schema, pack, packed))
    return StepArrays(explorer_id=int(ids[layout.STEP_EXPLORER]), trajectory=int(ids[layout.STEP_TRAJECTORY]),
                      step=int(ids[layout.STEP_INDEX]), weights_version=int(ids[layout.STEP_WEIGHTS]),
                      frames=values["frame"], row=values["step"], append=values["append"])


def read_frames(store: MemoryStore, explorer_id: int, slot: int, name: str, first: int, stop: int) -> np.ndarray:
    """Frames first .. stop - 1 of frame array `name` (frame 0: the start frame)."""
    return _read(store, f"{_prefix(explorer_id, slot)}/{name}", layout.frame_rows(store.settings, first, stop))
