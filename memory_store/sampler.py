"""The learner's side of the memory: seeded batches of committed items, read seqlock-style, prefetched."""

from __future__ import annotations

import logging
import queue
import threading
import time
import zlib
from typing import Mapping

import numpy as np

from memory_store import layout
from memory_store.batch import (
    Batch, BatchIds, RaggedArray, SamplingKind, SlotView, frame_step, item_count, item_index, newest_items,
    uniform_items,
)
from memory_store.errors import DamagedStoreError, SampleTimeout
from memory_store.integrity import RefusedItem, RefusedItems
from memory_store.item_reader import ItemDamage, ItemReader
from memory_store.store import MemoryStore

logger = logging.getLogger(__name__)


class MemorySampler:
    """Samples batches of named kinds from every explorer's committed steps.

    kinds: name -> SamplingKind (the schema user's; e.g. depth windows, occupancy steps).
    seed: seeds one generator per (kind, batch size), so draws repeat for the same memory.
    prefetch_depth: uniform draws built ahead by a background thread per (kind, batch size);
      0 builds each batch in the caller.
    batch_timeout_s: bound on the time sample() may take; SampleTimeout past it.
    cache_slots: slot-constant data (slot arrays, step tables) kept for this many slots.
    with_newest: add the newest committed item of each explorer to every batch, on top of
      the uniform draws (the paper adds the newly acquired data to the random samples).
      They are read when sample() is called, never prefetched, so a batch holds what was
      committed last even when its uniform draws were read ahead.

    A read is accepted only if the slot's generation is the same before and after it
    (the writer bumps it before reusing a slot), so no item mixes two trajectories.
    An item with a chunk missing or failing its checksum is refused, never read as zeros:
    a uniform draw is drawn again, a damaged newest item leaves its explorer out of that
    batch; `refused` counts and names them (logged once per item, as a warning).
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
        self._reader = ItemReader(store, cache_slots)
        self._rngs: dict[tuple[str, int], np.random.Generator] = {}
        # (kind, explorer) -> ((slot, generation, index), data) of the newest item last read:
        # several updates in a row between two commits read it once.
        self._newest_read: dict[tuple[str, int], tuple[tuple[int, int, int], dict]] = {}
        self._prefetchers: dict[tuple[str, int], _Prefetcher] = {}
        self._explorers: list[int] = []
        self._explorers_listed_at = -1e9
        self.discarded_reads = 0
        self.refused = RefusedItems(logger)

    @classmethod
    def from_config(cls, store: MemoryStore, kinds: Mapping[str, SamplingKind], config, seed: int,
                    with_newest: bool = True) -> "MemorySampler":
        """From a memory_store.config.MemoryConfig."""
        return cls(
            store, kinds, seed=seed, prefetch_depth=config.prefetch_depth,
            batch_timeout_s=config.batch_timeout_s, cache_slots=config.cache_slots, with_newest=with_newest,
        )

    # ---- public ---------------------------------------------------------------------------
    def sample(self, kind: str, batch_size: int) -> Batch:
        """A batch of `kind`: the newest committed item of each explorer (with_newest) plus
        `batch_size` uniform draws with replacement over every committed item, within
        batch_timeout_s or SampleTimeout."""
        if kind not in self.kinds:
            raise KeyError(f"unknown sampling kind {kind!r}; known: {sorted(self.kinds)}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        deadline = time.monotonic() + self.batch_timeout_s
        if self.prefetch_depth == 0:
            return self.build(kind, batch_size, deadline)
        key = (kind, batch_size)
        if key not in self._prefetchers:
            self._prefetchers[key] = _Prefetcher(self, kind, batch_size, self.prefetch_depth)
        try:
            got = self._prefetchers[key].queue.get(timeout=max(deadline - time.monotonic(), 0.0))
        except queue.Empty:
            raise SampleTimeout(
                f"no batch of kind {kind!r} within {self.batch_timeout_s:.1f} s "
                f"(nothing committed yet, or the store is too slow)"
            ) from None
        if isinstance(got, BaseException):
            raise got
        return self._assemble(kind, self.kinds[kind], self._newest(kind, deadline) + got)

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
            if table is None:
                continue
            for slot in range(table.shape[0] - 1):
                row = table[slot]
                if row[layout.TRAJECTORY] >= 0 and row[layout.COMMITTED] > 0:
                    views.append(SlotView(explorer, slot, int(row[layout.GENERATION]), int(row[layout.TRAJECTORY]),
                                          int(row[layout.COMMITTED]), int(row[layout.BEGIN_WEIGHTS])))
        return views

    def inserted_steps(self) -> int:
        """Steps committed so far by all explorers together, dropped trajectories included:
        the insert count a learner rate-limits against."""
        tables = [self._read_commit_table(e) for e in self._explorer_ids()]
        return int(sum(t[-1, layout.TOTAL_STEPS] for t in tables if t is not None))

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
            data = self._read_items(kind, [(view, index, False)])[0]
            fresh = self._read_commit_table(explorer_id)
            if fresh[view.slot, layout.GENERATION] != view.generation:
                break
            if isinstance(data, ItemDamage):
                raise DamagedStoreError(f"memory store at {self.store.url} is damaged: "
                                        f"{self._refused(kind_name, view, index, data).describe()}")
            return self._assemble(kind_name, kind, [(view, index, False, data)])
        raise KeyError(f"explorer {explorer_id} trajectory {trajectory} item {index} of kind {kind_name!r} "
                       f"is not in the memory")

    def build(self, kind_name: str, batch_size: int, deadline: float) -> Batch:
        """Draw and read one batch now, in the caller: `batch_size` uniform draws, then the
        newest item of each explorer (with_newest), newest first in the batch."""
        uniform = self._uniform(kind_name, batch_size, deadline)
        return self._assemble(kind_name, self.kinds[kind_name], self._newest(kind_name, deadline) + uniform)

    def _uniform(self, kind_name: str, draws: int, deadline: float) -> list[tuple[SlotView, int, bool, dict]]:
        """`draws` uniform items, read and checked; what the prefetch threads build ahead.
        An item whose slot was reused while it was read is dropped and drawn again."""
        kind = self.kinds[kind_name]
        key = (kind_name, draws)
        with self._lock:
            if key not in self._rngs:
                self._rngs[key] = np.random.default_rng([self.seed, zlib.crc32(kind_name.encode()), draws])
        rng = self._rngs[key]
        accepted: list[tuple[SlotView, int, bool, dict]] = []
        while True:
            views = self.committed_views()
            items = uniform_items(rng, kind, views, draws - len(accepted), self._n)
            if items:
                accepted += self._read_checked(kind_name, items)[0]
                if len(accepted) == draws:
                    return accepted
            if time.monotonic() > deadline:
                raise SampleTimeout(
                    f"kind {kind_name!r}: {len(accepted)} of {draws} items within the time bound "
                    f"({len(views)} slots with committed steps, {len(self.refused.items)} items refused as damaged)"
                )
            if not items:
                time.sleep(self.poll_interval_s)

    def _newest(self, kind_name: str, deadline: float) -> list[tuple[SlotView, int, bool, dict]]:
        """The newest committed item of each explorer that has one, as the commit tables say
        now ([] without with_newest). A read the writer invalidated (a ring of one slot) is
        retried for that explorer alone, so none comes twice."""
        if not self.with_newest:
            return []
        kind = self.kinds[kind_name]
        accepted: dict[int, tuple[SlotView, int, bool, dict]] = {}
        refused: set[int] = set()  # explorers whose newest item is damaged: none of theirs in this batch
        while True:
            items = newest_items(kind, self.committed_views(), self._n, skip=frozenset(accepted) | refused)
            to_read = []
            for view, index, newest in items:
                with self._lock:
                    known = self._newest_read.get((kind_name, view.explorer_id))
                if known is not None and known[0] == (view.slot, view.generation, index):
                    accepted[view.explorer_id] = (view, index, newest, known[1])
                else:
                    to_read.append((view, index, newest))
            read, damaged = self._read_checked(kind_name, to_read)
            for view, index, newest, data in read:
                with self._lock:
                    self._newest_read[(kind_name, view.explorer_id)] = ((view.slot, view.generation, index), data)
                accepted[view.explorer_id] = (view, index, newest, data)
            refused.update(view.explorer_id for view, _, _ in damaged)
            if len(read) + len(damaged) == len(to_read):
                return [accepted[e] for e in sorted(accepted)]
            if time.monotonic() > deadline:
                raise SampleTimeout(f"kind {kind_name!r}: the newest items were overwritten while read "
                                    f"until the time bound")

    def _read_checked(self, kind_name: str, items: list[tuple[SlotView, int, bool]]) -> tuple[list, list]:
        """(accepted, refused): (view, index, newest, data) of the items whose slot still has
        the generation it was drawn with once read (seqlock; the others are counted in
        discarded_reads), and the items refused as damaged (their slot unchanged, so the
        damage is the trajectory's own; one refused before is refused without a read)."""
        refused = [it for it in items if self.refused.known(RefusedItems.key(kind_name, it[0], it[1]))]
        items = [it for it in items if it not in refused]
        if not items:
            return [], refused
        read = [(v, i, nw, d) for (v, i, nw), d in zip(items, self._read_items(self.kinds[kind_name], items))]
        fresh = {e: self._read_commit_table(e) for e in {v.explorer_id for v, *_ in read}}
        accepted = []
        for view, index, newest, data in read:
            if fresh[view.explorer_id][view.slot, layout.GENERATION] != view.generation:
                self.discarded_reads += 1
            elif isinstance(data, ItemDamage):
                self._refused(kind_name, view, index, data)
                refused.append((view, index, newest))
            else:
                accepted.append((view, index, newest, data))
        self.refused.accept(len(accepted))
        return accepted, refused

    def _read_items(self, kind: SamplingKind, items: list[tuple[SlotView, int, bool]]) -> list[dict | ItemDamage]:
        """Every read of item data goes through here (memory_store/item_reader.py)."""
        return self._reader.read(kind, items)

    def _refused(self, kind_name: str, view: SlotView, index: int, damage: ItemDamage) -> RefusedItem:
        window = self.kinds[kind_name].mode == "window"
        item = RefusedItem(kind_name, view.explorer_id, view.trajectory, view.slot, view.generation,
                           frame_step(index, self._n) if window else index, index if window else -1,
                           damage.array, damage.reason)
        self.refused.refuse(RefusedItems.key(kind_name, view, index), item)
        return item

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
                    raise ValueError(f"sampling kind {name!r}: window mode reads frame arrays only, "
                                     f"{array!r} is {spec.kind!r}")

    def _explorer_ids(self) -> list[int]:
        """The store's explorers, listed again at most once a second."""
        now = time.monotonic()
        if now - self._explorers_listed_at > 1.0:
            self._explorers = self.store.explorer_ids()
            self._explorers_listed_at = now
        return self._explorers

    def _read_commit_table(self, explorer: int) -> np.ndarray | None:
        """The explorer's commit table, or None while its writer is still creating it; an
        unreadable one stops the sampler, naming the file (nothing of the explorer can be told
        apart then)."""
        return self.store.read_commit_table(explorer, missing_ok=True)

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
    """A daemon thread keeping up to `depth` ready lists of uniform draws (read items) of one
    (kind, batch size); each list is handed out once, in the order drawn."""

    def __init__(self, sampler: MemorySampler, kind: str, batch_size: int, depth: int):
        self.queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._sampler, self._kind, self._batch_size = sampler, kind, batch_size
        self._thread = threading.Thread(target=self._run, name=f"memory-prefetch-{kind}-{batch_size}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                got = self._sampler._uniform(self._kind, self._batch_size,
                                             time.monotonic() + self._sampler.batch_timeout_s)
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
