"""The learner's side of the memory: seeded batches of committed items, read seqlock-style, prefetched."""

from __future__ import annotations

import queue
import threading
import time
import zlib
from collections import OrderedDict
from typing import Mapping

import numpy as np
import zarr
from zarr.core.sync import sync

from memory_store import layout
from memory_store.batch import (
    Batch, BatchIds, RaggedArray, SamplingKind, SlotView, draw_items, frame_step, item_count, item_index,
)
from memory_store.errors import MemoryStoreError, SampleTimeout
from memory_store.store import MemoryStore


class MemorySampler:
    """Samples batches of named kinds from every explorer's committed steps.

    kinds: name -> SamplingKind (the schema user's; e.g. depth windows, occupancy steps).
    seed: seeds one generator per (kind, batch size), so draws repeat for the same memory.
    prefetch_depth: batches built ahead by a background thread per (kind, batch size);
      0 builds each batch in the caller.
    batch_timeout_s: bound on the time sample() may take; SampleTimeout past it.
    cache_slots: slot-constant data (slot arrays, step tables) kept for this many slots.
    with_newest: add the newest committed item of each explorer to every batch (the
      paper adds newly acquired data to every replay batch).

    A read is accepted only if the slot's generation is the same before and after it
    (the writer bumps it before reusing a slot), so no item mixes two trajectories.
    """

    def __init__(
        self,
        store: MemoryStore,
        kinds: Mapping[str, SamplingKind],
        seed: int = 0,
        prefetch_depth: int = 2,
        batch_timeout_s: float = 10.0,
        cache_slots: int = 64,
        with_newest: bool = True,
        poll_interval_s: float = 0.02,
    ):
        self.store = store
        self.kinds = dict(kinds)
        self.seed = int(seed)
        self.prefetch_depth = int(prefetch_depth)
        self.batch_timeout_s = float(batch_timeout_s)
        self.with_newest = with_newest
        self.poll_interval_s = poll_interval_s
        self._n = store.settings.frames_per_step
        self._validate_kinds()
        self._lock = threading.Lock()
        self._arrays: dict[tuple[int, int, str], zarr.Array] = {}
        self._commit_arrays: dict[int, zarr.Array] = {}
        self._cache: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._cache_slots = max(1, int(cache_slots))
        self._rngs: dict[tuple[str, int], np.random.Generator] = {}
        self._prefetchers: dict[tuple[str, int], _Prefetcher] = {}
        self._explorers: list[int] = []
        self._explorers_listed_at = -1e9
        self.discarded_reads = 0

    @classmethod
    def from_config(cls, store: MemoryStore, kinds: Mapping[str, SamplingKind], config, seed: int) -> "MemorySampler":
        """From a memory_store.config.MemoryConfig."""
        return cls(
            store, kinds, seed=seed, prefetch_depth=config.prefetch_depth,
            batch_timeout_s=config.batch_timeout_s, cache_slots=config.cache_slots,
        )

    # ---- public ---------------------------------------------------------------------------
    def sample(self, kind: str, batch_size: int) -> Batch:
        """A batch of `batch_size` items of `kind`, within batch_timeout_s or SampleTimeout."""
        if kind not in self.kinds:
            raise KeyError(f"unknown sampling kind {kind!r}; known: {sorted(self.kinds)}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if self.prefetch_depth == 0:
            return self.build(kind, batch_size, time.monotonic() + self.batch_timeout_s)
        key = (kind, batch_size)
        if key not in self._prefetchers:
            self._prefetchers[key] = _Prefetcher(self, kind, batch_size, self.prefetch_depth)
        try:
            got = self._prefetchers[key].queue.get(timeout=self.batch_timeout_s)
        except queue.Empty:
            raise SampleTimeout(
                f"no batch of kind {kind!r} within {self.batch_timeout_s:.1f} s "
                f"(nothing committed yet, or the store is too slow)"
            ) from None
        if isinstance(got, BaseException):
            raise got
        return got

    def close(self) -> None:
        """Stop the prefetch threads."""
        for prefetcher in self._prefetchers.values():
            prefetcher.stop()
        self._prefetchers.clear()

    def __enter__(self) -> "MemorySampler":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def committed_views(self) -> list[SlotView]:
        """Every slot of every explorer with its committed steps, as the commit tables say now."""
        views = []
        for explorer in self._explorer_ids():
            table = self._read_commit_table(explorer)
            for slot in range(table.shape[0]):
                row = table[slot]
                if row[layout.TRAJECTORY] >= 0 and row[layout.COMMITTED] > 0:
                    views.append(SlotView(explorer, slot, int(row[layout.GENERATION]), int(row[layout.TRAJECTORY]),
                                          int(row[layout.COMMITTED]), int(row[layout.BEGIN_WEIGHTS])))
        return views

    def read(self, kind_name: str, explorer_id: int, trajectory: int, index: int) -> Batch:
        """One item, named: step `index` (mode step) or target frame `index` (mode window) of a
        trajectory still held in the memory; KeyError if it is not held or not committed."""
        kind = self.kinds[kind_name]
        for view in self.committed_views():
            if (view.explorer_id, view.trajectory) != (explorer_id, trajectory):
                continue
            first = item_index(kind, 0)
            last = item_index(kind, item_count(kind, view.committed, self._n) - 1)
            if not first <= index <= last:
                break
            data = self._read_item(kind, view, index)
            fresh = self._read_commit_table(explorer_id)
            if fresh[view.slot, layout.GENERATION] != view.generation:
                break
            return self._assemble(kind_name, kind, [(view, index, False, data)])
        raise KeyError(f"explorer {explorer_id} trajectory {trajectory} item {index} of kind {kind_name!r} is not in the memory")

    def build(self, kind_name: str, batch_size: int, deadline: float) -> Batch:
        """Draw and read one batch now (what the prefetch threads call)."""
        kind = self.kinds[kind_name]
        key = (kind_name, batch_size)
        with self._lock:
            if key not in self._rngs:
                self._rngs[key] = np.random.default_rng([self.seed, zlib.crc32(kind_name.encode()), batch_size])
        rng = self._rngs[key]
        accepted: list[tuple[SlotView, int, bool, dict]] = []
        while True:
            views = self.committed_views()
            missing = batch_size - len(accepted)
            # A retry after a discarded read tops the batch up without a second newest item.
            have_newest = frozenset(v.explorer_id for v, _, newest, _ in accepted if newest)
            items = draw_items(rng, kind, views, missing, self._n, self.with_newest, have_newest)
            if items:
                read = [(view, index, newest, self._read_item(kind, view, index)) for view, index, newest in items]
                fresh = {e: self._read_commit_table(e) for e in {v.explorer_id for v, *_ in read}}
                for view, index, newest, data in read:
                    if fresh[view.explorer_id][view.slot, layout.GENERATION] == view.generation:
                        accepted.append((view, index, newest, data))
                    else:
                        self.discarded_reads += 1
                if len(accepted) >= batch_size:
                    return self._assemble(kind_name, kind, accepted[:batch_size])
            if time.monotonic() > deadline:
                raise SampleTimeout(
                    f"kind {kind_name!r}: {len(accepted)} of {batch_size} items within the time bound "
                    f"({sum(1 for _ in views)} slots with committed steps)"
                )
            if not items:
                time.sleep(self.poll_interval_s)

    # ---- reading --------------------------------------------------------------------------
    def _validate_kinds(self) -> None:
        schema = self.store.schema
        for name, kind in self.kinds.items():
            for array in kind.arrays:
                try:
                    spec = schema[array]
                except KeyError as err:
                    raise ValueError(f"sampling kind {name!r}: {err.args[0]}") from None
                if kind.mode == "window" and spec.kind != "frame":
                    raise ValueError(f"sampling kind {name!r}: window mode reads frame arrays only, {array!r} is {spec.kind!r}")

    def _explorer_ids(self) -> list[int]:
        now = time.monotonic()
        if now - self._explorers_listed_at > 1.0:
            store = self.store.root.store
            prefix = self.store.root.path

            async def names():
                return [n async for n in store.list_dir(prefix)]

            ids = [layout.parse_explorer_name(n) for n in sync(names())]
            self._explorers = sorted(i for i in ids if i is not None)
            self._explorers_listed_at = now
        return self._explorers

    def _read_commit_table(self, explorer: int) -> np.ndarray:
        if explorer not in self._commit_arrays:
            self._commit_arrays[explorer] = self.store.open_array(f"{layout.explorer_name(explorer)}/{layout.COMMIT}")
        return self._commit_arrays[explorer][...]

    def _array(self, explorer: int, slot: int, name: str) -> zarr.Array:
        key = (explorer, slot, name)
        array = self._arrays.get(key)
        if array is None:
            path = f"{layout.explorer_name(explorer)}/{layout.slot_name(slot)}/{name}"
            array = self._arrays[key] = self.store.open_array(path)
        return array

    def _cached(self, key: tuple, load) -> np.ndarray:
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
        value = load()
        with self._lock:
            self._cache[key] = value
            while len(self._cache) > 4 * self._cache_slots:
                self._cache.popitem(last=False)
        return value

    def _step_row(self, view: SlotView, step: int) -> np.ndarray:
        key = ("steps", view.explorer_id, view.slot, view.generation, step)
        return self._cached(key, lambda: self._array(view.explorer_id, view.slot, layout.STEPS)[step])

    def _read_item(self, kind: SamplingKind, view: SlotView, index: int) -> dict:
        """The arrays of one item; a dict with '_step', '_frame', '_weights' ids besides the data."""
        schema, n = self.store.schema, self._n
        e, s = view.explorer_id, view.slot
        out: dict = {}
        try:
            if kind.mode == "window":
                step = frame_step(index, n)
                for name in kind.arrays:
                    out[name] = self._array(e, s, name)[index - kind.previous:index + kind.following + 1]
                out["_frame"] = index
            else:
                step = index
                step_row = self._step_row(view, step)
                for name in kind.arrays:
                    spec = schema[name]
                    array = self._array(e, s, name)
                    if spec.kind == "step":
                        out[name] = array[step]
                    elif spec.kind == "frame":
                        out[name] = array[step * n + 1:(step + 1) * n + 1]
                    elif spec.kind == "slot":
                        out[name] = self._cached(("slot", e, s, view.generation, name), lambda a=array: a[...])
                    else:
                        group = schema.append_groups.index(spec.append_group)
                        end = int(step_row[layout.STEP_FIXED_COLUMNS + group])
                        out[name] = array[:end]
                out["_frame"] = -1
            out["_step"] = step
            out["_weights"] = view.begin_weights if step < 0 else int(self._step_row(view, step)[layout.STEP_WEIGHTS])
        except MemoryStoreError:
            raise
        except Exception as err:
            raise MemoryStoreError(
                f"reading {layout.explorer_name(e)}/{layout.slot_name(s)} item {index} failed: {err!r}"
            ) from err
        return out

    def _assemble(self, kind_name: str, kind: SamplingKind, accepted: list) -> Batch:
        schema = self.store.schema
        arrays, ragged = {}, {}
        for name in kind.arrays:
            parts = [data[name] for *_, data in accepted]
            if kind.mode == "step" and schema[name].kind == "append":
                splits = np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64)
                ragged[name] = RaggedArray(np.concatenate(parts, axis=0), splits)
            else:
                arrays[name] = np.stack(parts)
        col = lambda f, dtype=np.int64: np.array([f(v, i, nw, d) for v, i, nw, d in accepted], dtype=dtype)  # noqa: E731
        ids = BatchIds(
            explorer_id=col(lambda v, i, nw, d: v.explorer_id),
            trajectory=col(lambda v, i, nw, d: v.trajectory),
            slot=col(lambda v, i, nw, d: v.slot),
            generation=col(lambda v, i, nw, d: v.generation),
            step=col(lambda v, i, nw, d: d["_step"]),
            frame=col(lambda v, i, nw, d: d["_frame"]),
            weights_version=col(lambda v, i, nw, d: d["_weights"]),
            newest=col(lambda v, i, nw, d: nw, bool),
        )
        return Batch(kind=kind_name, arrays=arrays, ragged=ragged, ids=ids)


class _Prefetcher:
    """A daemon thread keeping up to `depth` ready batches of one (kind, batch size)."""

    def __init__(self, sampler: MemorySampler, kind: str, batch_size: int, depth: int):
        self.queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._sampler, self._kind, self._batch_size = sampler, kind, batch_size
        self._thread = threading.Thread(target=self._run, name=f"memory-prefetch-{kind}-{batch_size}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                got = self._sampler.build(self._kind, self._batch_size, time.monotonic() + self._sampler.batch_timeout_s)
            except SampleTimeout:
                continue  # nothing committed yet: keep waiting; the caller's own timeout reports it
            except BaseException as err:  # handed to the caller, who raises it
                got = err
            while not self._stop.is_set():
                try:
                    self.queue.put(got, timeout=0.1)
                    break
                except queue.Full:
                    continue
            if isinstance(got, BaseException):
                return

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
