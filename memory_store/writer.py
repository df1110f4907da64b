"""The one writer of an explorer's group: a ring of K trajectory slots, commit markers written last."""

from __future__ import annotations

import asyncio
import json
import queue
import threading
from typing import Mapping

import numpy as np
import zarr
from zarr.core.sync import sync

from memory_store import layout
from memory_store.errors import DamagedStoreError, RecordError, WriterStateError
from memory_store.records import StepArrays, TrajectoryMeta
from memory_store.schema import ArraySpec
from memory_store.store import MemoryStore


def _conform(spec: ArraySpec, value, shape: tuple[int, ...], what: str) -> np.ndarray:
    """value as spec's dtype with the given shape, or a RecordError naming the array."""
    array = np.asarray(value)
    if array.shape != shape:
        raise RecordError(f"{what} '{spec.name}': shape {array.shape}, expected {shape}")
    target = spec.np_dtype
    if array.dtype != target:
        # Same-kind casts only (float32 depth -> float16 is fine, float -> uint8 is refused)
        # so a caller cannot silently store a wrongly scaled image.
        if not np.can_cast(array.dtype, target, casting="same_kind"):
            raise RecordError(f"{what} '{spec.name}': dtype {array.dtype} cannot be stored as {target}")
        array = array.astype(target)
    return np.array(array, order="C", copy=True)


def _write_all(writes: list[tuple[zarr.Array, object, np.ndarray]]) -> None:
    """All the writes at once, so chunks compress in parallel (zarr encodes in worker threads);
    returns once every one of them is stored."""

    async def gather():
        await asyncio.gather(*(array._async_array.setitem(selection, value) for array, selection, value in writes))

    sync(gather())


def _check_names(given: Mapping, specs: tuple[ArraySpec, ...], what: str) -> None:
    expected = {s.name for s in specs}
    missing, extra = sorted(expected - set(given)), sorted(set(given) - expected)
    if missing or extra:
        raise RecordError(f"{what}: missing arrays {missing}, unknown arrays {extra}")


class MemoryWriter:
    """Writes the trajectories of one explorer into slots explorer_XXX/slot_{t mod K}.

    Only one MemoryWriter may exist per explorer at a time (it is the only writer of its
    group). Opening one on a group that already holds trajectories continues the ring:
    the next trajectory id is one more than the newest stored, and trajectories that were
    cut off stay readable up to their last committed step.

    background: do the writes (compression, I/O) in a thread, in call order, so the
      explorer goes on while a step is stored; at most `queue_steps` calls wait. Records are
      checked (and copied) in the caller, so a RecordError still comes at once; a storage
      error comes from the next call, flush() or close(). Data of a step still reaches the
      disk before its commit marker. Without it every call returns once stored.
    """

    def __init__(self, store: MemoryStore, explorer_id: int, background: bool = False, queue_steps: int = 2):
        if not isinstance(explorer_id, (int, np.integer)) or explorer_id < 0:
            raise ValueError(f"explorer_id must be an int >= 0, got {explorer_id!r}")
        self.store = store
        self.explorer_id = int(explorer_id)
        self.schema = store.schema
        self.settings = store.settings
        self._group_name = layout.explorer_name(self.explorer_id)
        self._group = self._open_or_create_group()
        self._commit_array = self._group[layout.COMMIT].with_config(layout.ARRAY_CONFIG)
        self._table = self._read_table()
        self._arrays: dict[str, zarr.Array] = {}
        self._slot: int | None = None
        self._trajectory: int | None = None
        self._ends: np.ndarray = np.zeros(len(self.schema.append_groups), dtype=np.int64)
        self._tails: dict[str, np.ndarray] = {}   # rows of each append array's last chunk so far
        self._stored_specs = dict(layout.stored_arrays(self.schema))
        self._capacity = {
            g: next(a.capacity for a in self.schema.of_kind("append") if a.append_group == g)
            for g in self.schema.append_groups
        }
        self._background = background
        self._error: BaseException | None = None
        if background:
            self._queue: queue.Queue = queue.Queue(maxsize=max(1, queue_steps))
            self._thread = threading.Thread(target=self._run, name=f"memory-writer-{explorer_id}", daemon=True)
            self._thread.start()

    @classmethod
    def from_config(cls, store: MemoryStore, explorer_id: int, config) -> "MemoryWriter":
        """From a memory_store.config.MemoryConfig."""
        return cls(store, explorer_id, background=config.background_writer)

    # ---- state ----------------------------------------------------------------------------
    @property
    def trajectory(self) -> int | None:
        """Id of the open trajectory (None when none is open)."""
        return self._trajectory

    @property
    def slot(self) -> int | None:
        return self._slot

    @property
    def committed_steps(self) -> int:
        """Steps of the open trajectory accepted so far (stored, or queued in background mode)."""
        return 0 if self._slot is None else int(self._table[self._slot, layout.COMMITTED])

    @property
    def next_trajectory(self) -> int:
        return int(self._table[:-1, layout.TRAJECTORY].max()) + 1

    # ---- the three calls ------------------------------------------------------------------
    def begin_trajectory(
        self,
        meta: TrajectoryMeta,
        slot_arrays: Mapping[str, np.ndarray],
        frame0: Mapping[str, np.ndarray],
    ) -> int:
        """Open the next slot of the ring for a new trajectory; returns its trajectory id.

        slot_arrays: name -> row_shape for every array of kind "slot".
        frame0: name -> row_shape for every array of kind "frame" (the start frame).
        An open trajectory that was not ended stays as it is (cut, readable up to its commits).
        """
        self._raise_error()
        if meta.explorer_id != self.explorer_id:
            raise RecordError(f"trajectory meta of explorer {meta.explorer_id} "
                              f"given to the writer of explorer {self.explorer_id}")
        try:
            attrs = json.loads(json.dumps({
                "scene": str(meta.scene), "seed": int(meta.seed),
                "weights_version": int(meta.weights_version), "extra": dict(meta.attrs),
            }))
        except (TypeError, ValueError) as err:
            raise RecordError(f"trajectory meta is not JSON-serialisable: {err}") from err
        _check_names(slot_arrays, self.schema.of_kind("slot"), "begin_trajectory slot_arrays")
        _check_names(frame0, self.schema.of_kind("frame"), "begin_trajectory frame0")
        slot_data = {s.name: _conform(s, slot_arrays[s.name], s.row_shape, "slot array")
                     for s in self.schema.of_kind("slot")}
        frame_data = {s.name: _conform(s, frame0[s.name], s.row_shape, "frame 0 of")
                      for s in self.schema.of_kind("frame")}

        trajectory = self.next_trajectory
        slot = trajectory % self.settings.slots_per_explorer
        # Invalidate first: from here on no reader accepts data read from this slot under
        # its previous generation, whatever we overwrite next.
        row = self._table[slot]
        row[layout.GENERATION] += 1
        row[layout.TRAJECTORY] = trajectory
        row[layout.COMMITTED] = 0
        row[layout.COMPLETE] = 0
        row[layout.BEGIN_WEIGHTS] = int(meta.weights_version)
        self._table[-1, layout.TOTAL_TRAJECTORIES] += 1
        invalidated = self._table.copy()
        generation = int(row[layout.GENERATION])
        self._slot, self._trajectory = slot, trajectory
        self._ends[:] = 0
        self._tails = {}

        def store_it():
            self._write_table(invalidated)
            group = self._ensure_slot(slot)
            group.attrs.update({"trajectory": trajectory, "generation": generation, **attrs})
            writes = [(self._arrays[name], Ellipsis, data) for name, data in slot_data.items()]
            writes += [(self._arrays[name], layout.frame_row(self.settings, 0), data)
                       for name, data in frame_data.items()]
            _write_all(writes)

        self._submit(store_it)
        return trajectory

    def write_step(self, record: StepArrays) -> None:
        """Write one step's data, then its commit marker. A bad record writes nothing."""
        self._raise_error()
        if self._slot is None:
            raise WriterStateError("write_step before begin_trajectory (or after end_trajectory)")
        step = self.committed_steps
        ids = (record.explorer_id, record.trajectory, record.step)
        if ids != (self.explorer_id, self._trajectory, step):
            raise WriterStateError(
                f"step record for (explorer, trajectory, step) = {ids}, but the writer expects "
                f"{(self.explorer_id, self._trajectory, step)}"
            )
        if step >= self.settings.steps_per_trajectory:
            raise WriterStateError(f"trajectory {self._trajectory} already has all {step} steps")
        frames, rows, appends, added = self._conformed(record, step)
        weights_version = int(record.weights_version)
        planned = self._planned(step, frames, rows, appends, added)
        self._ends = self._ends + added
        step_row = np.concatenate([
            np.array([self.explorer_id, self._trajectory, step, weights_version], dtype=np.int64), self._ends,
        ])
        planned.append((layout.STEPS, step, step_row))
        self._table[self._slot, layout.COMMITTED] = step + 1
        self._table[-1, layout.TOTAL_STEPS] += 1
        committed = self._table.copy()

        def store_it():
            _write_all([(self._arrays[name], selection, data) for name, selection, data in planned])
            # The commit marker goes last: a reader that sees committed = step + 1 finds all of the above.
            self._write_table(committed)

        self._submit(store_it)

    def _conformed(self, record: StepArrays, step: int):
        """(frames, rows, appends, rows added per append group) of `record`, checked against the
        schema and conformed to its dtypes and shapes; raises RecordError before anything is written."""
        n = self.settings.frames_per_step
        schema = self.schema
        _check_names(record.frames, schema.of_kind("frame"), f"step {step} frames")
        _check_names(record.row, schema.of_kind("step"), f"step {step} row")
        _check_names(record.append, schema.of_kind("append"), f"step {step} append")
        frames = {s.name: _conform(s, record.frames[s.name], (n, *s.row_shape), "frames of")
                  for s in schema.of_kind("frame")}
        rows = {s.name: _conform(s, record.row[s.name], s.row_shape, "step row of") for s in schema.of_kind("step")}
        appends: dict[str, np.ndarray] = {}
        added = np.zeros_like(self._ends)
        for g, group in enumerate(schema.append_groups):
            members = [s for s in schema.of_kind("append") if s.append_group == group]
            lengths = {np.shape(record.append[s.name])[0] if np.ndim(record.append[s.name]) else -1 for s in members}
            if len(lengths) != 1 or -1 in lengths:
                raise RecordError(f"step {step}: append group '{group}' got row counts {sorted(lengths)} "
                                  f"across its arrays")
            k = lengths.pop()
            if self._ends[g] + k > self._capacity[group]:
                raise RecordError(
                    f"step {step}: append group '{group}' would hold {self._ends[g] + k} rows, "
                    f"capacity is {self._capacity[group]}"
                )
            for s in members:
                appends[s.name] = _conform(s, record.append[s.name], (k, *s.row_shape), "append rows of")
            added[g] = k
        return frames, rows, appends, added

    def _planned(self, step: int, frames: dict, rows: dict, appends: dict, added: np.ndarray) -> list:
        """(array name, selection, data) of every write of the step but its step-table row; the
        append groups' rows go after their current ends (self._ends, not yet advanced)."""
        n = self.settings.frames_per_step
        schema = self.schema
        rows_of_frames = layout.frame_rows(self.settings, step * n + 1, (step + 1) * n + 1)
        planned = [(name, rows_of_frames, data) for name, data in frames.items()]
        planned += [(name, step, data) for name, data in rows.items() if not schema[name].pack]
        for s in schema.of_kind("append"):
            g = schema.append_groups.index(s.append_group)
            if added[g] and not s.pack:
                planned.append((s.name, *self._whole_chunks(s.name, int(self._ends[g]), appends[s.name])))
        for pack, members in schema.packs.items():
            if members[0].kind == "step":
                planned.append((layout.pack_name(pack), step, layout.pack_rows(schema, pack, rows, ())))
                continue
            g = schema.append_groups.index(members[0].append_group)
            k = int(added[g])
            if k:
                planned.append((layout.pack_name(pack), *self._whole_chunks(
                    layout.pack_name(pack), int(self._ends[g]), layout.pack_rows(schema, pack, appends, (k,)))))
        return planned

    def end_trajectory(self) -> None:
        """Mark the open trajectory complete; the slot stays readable until the ring reuses it."""
        self._raise_error()
        if self._slot is None:
            raise WriterStateError("end_trajectory without an open trajectory")
        self._table[self._slot, layout.COMPLETE] = 1
        completed = self._table.copy()
        self._submit(lambda: self._write_table(completed))
        self._slot = self._trajectory = None

    def flush(self) -> None:
        """Return once everything accepted so far is stored (raises a background write's error)."""
        if self._background:
            self._queue.join()
        self._raise_error()

    def close(self) -> None:
        """Flush, then stop the background thread (if any). The writer is unusable after."""
        try:
            self.flush()
        finally:
            if self._background and self._thread.is_alive():
                self._queue.put(None)
                self._thread.join()

    def __enter__(self) -> "MemoryWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- internals ------------------------------------------------------------------------
    def _whole_chunks(self, name: str, start: int, rows: np.ndarray) -> tuple[slice, np.ndarray]:
        """(selection, data) appending `rows` at row `start` of append array `name` as whole
        chunks: the rows of the last chunk written so far come from memory and the chunk's
        unused end is zeros (past every committed end offset, so nobody reads it), which
        spares zarr reading and decoding a partial chunk before rewriting it."""
        spec = self._stored_specs[name]
        chunk = layout.array_chunks(spec, self.settings)[0]
        capacity = layout.array_shape(spec, self.settings)[0]
        first, end = (start // chunk) * chunk, start + len(rows)
        tail = self._tails.get(name)
        if tail is None or len(tail) != start - first:
            if start != first:   # no tail in memory: a partial write, zarr merges
                return slice(start, end), rows
            tail = rows[:0]
        stop = min(-(-end // chunk) * chunk, capacity)
        data = np.concatenate([tail, rows, np.zeros((stop - end, *rows.shape[1:]), dtype=rows.dtype)])
        last = (end // chunk) * chunk
        self._tails[name] = data[last - first:end - first].copy()
        return slice(first, stop), data


    def _open_or_create_group(self) -> zarr.Group:
        root = self.store.root
        K = self.settings.slots_per_explorer
        if self._group_name not in set(root.group_keys()):
            group = root.create_group(self._group_name, attributes={"explorer_id": self.explorer_id})
            group.create_array(
                layout.COMMIT, data=layout.empty_commit_table(K), chunks=(K + 1, layout.COMMIT_COLUMNS),
                compressors=layout.checksum(), config=layout.ARRAY_CONFIG,
            )
            return group
        try:
            group = root[self._group_name]
            group[layout.COMMIT]
        except Exception as err:
            raise DamagedStoreError(
                f"memory store at {self.store.url}: group {self._group_name} is damaged "
                f"(its commit table {layout.COMMIT} cannot be opened: {err!r})"
            ) from err
        return group

    def _read_table(self) -> np.ndarray:
        try:
            table = np.array(self._commit_array[...], dtype=np.int64)
        except Exception as err:
            raise self.store.unreadable(self._commit_array, f"{self._group_name}/{layout.COMMIT}", err) from err
        if table.shape != (self.settings.slots_per_explorer + 1, layout.COMMIT_COLUMNS):
            raise DamagedStoreError(
                f"memory store at {self.store.url}: {self._group_name}/{layout.COMMIT} has shape {table.shape}, "
                f"expected {(self.settings.slots_per_explorer + 1, layout.COMMIT_COLUMNS)}"
            )
        return table

    def _write_table(self, table: np.ndarray) -> None:
        self._commit_array[...] = table

    def _submit(self, store_it) -> None:
        self._raise_error()
        if not self._background:
            try:
                store_it()
            except BaseException as err:
                # The bookkeeping ran ahead of the disk: refuse further writes rather than
                # commit a later step over a hole. A new writer resumes from what is stored.
                self._error = err
                raise
            return
        if not self._thread.is_alive():
            raise WriterStateError(f"the background writer of explorer {self.explorer_id} was closed")
        self._queue.put(store_it)

    def _run(self) -> None:
        while True:
            store_it = self._queue.get()
            try:
                if store_it is None:
                    return
                if self._error is None:  # after a failure nothing more is written: no commit past a hole
                    store_it()
            except BaseException as err:
                self._error = err
            finally:
                self._queue.task_done()

    def _raise_error(self) -> None:
        if self._error is not None:
            raise self._error

    def _ensure_slot(self, slot: int) -> zarr.Group:
        """The slot's group with every array preallocated; arrays that do not fit are remade."""
        name = layout.slot_name(slot)
        group = self._group.require_group(name)
        try:
            with layout.quiet_numcodecs():
                existing = set(group.array_keys())
        except Exception:
            existing = set()  # unreadable member metadata: every array is remade
        arrays: dict[str, zarr.Array] = {}
        wanted = [(name, layout.array_shape(spec, self.settings), layout.array_chunks(spec, self.settings),
                   spec.np_dtype, spec)
                  for name, spec in layout.stored_arrays(self.schema)]
        step_cols = layout.STEP_FIXED_COLUMNS + len(self.schema.append_groups)
        wanted.append((layout.STEPS, (self.settings.steps_per_trajectory, step_cols), (1, step_cols),
                       np.dtype(np.int64), None))
        for array_name, shape, chunks, dtype, spec in wanted:
            with layout.quiet_numcodecs():
                arrays[array_name] = self._fitting_array(group, existing, array_name, shape, chunks, dtype, spec)
        self._arrays = arrays
        return group

    @staticmethod
    def _fitting_array(group, existing, array_name, shape, chunks, dtype, spec) -> zarr.Array:
        """The slot's array if its metadata fits the schema, else a freshly created one."""
        if array_name in existing:
            try:
                array = group[array_name]
                if array.shape == shape and array.chunks == chunks and array.dtype == dtype:
                    return array.with_config(layout.ARRAY_CONFIG)
            except Exception:
                pass  # damaged metadata: remade below, the slot was invalidated already
        filters, compressors = (layout.zarr_codecs(spec, layout.stored_typesize(spec)) if spec is not None
                                else ([], layout.checksum()))
        return group.create_array(
            array_name, shape=shape, chunks=chunks, dtype=dtype, filters=filters or None,
            compressors=compressors, fill_value=0, overwrite=True, config=layout.ARRAY_CONFIG,
        )
