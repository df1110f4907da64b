"""Reading the arrays of sampled items, a batch at a time, item by item on damage.

The sampler draws items (a step, or a window of frames, of one slot); this reads their
arrays in two concurrent rounds (the step-table rows they need, then all their data) through
the store's strict reads. An item one of whose chunks is missing or fails its checksum comes
back as an ItemDamage naming the array, never as zeros; the other items of the batch are
read as usual.
"""

from __future__ import annotations

import asyncio
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import zarr
from zarr.core.sync import sync

from memory_store import layout
from memory_store.batch import SamplingKind, SlotView, frame_step
from memory_store.errors import MemoryStoreError
from memory_store.integrity import DAMAGE_ERRORS, damage_reason
from memory_store.store import MemoryStore


@dataclass(frozen=True)
class ItemDamage:
    """Why an item could not be read: the stored array (as named in the slot) and its chunk's
    fault."""

    array: str
    reason: str


class ItemReader:
    """Reads items of a store's slots. Slot-constant data (slot arrays, step table rows, keyed by
    the slot's generation) are kept for about `cache_slots` slots; opened arrays are the store's
    (MemoryStore.reading_array).
    Thread-safe: the sampler's prefetch threads and its caller share one."""

    def __init__(self, store: MemoryStore, cache_slots: int = 64):
        self.store = store
        self._n = store.settings.frames_per_step
        self._lock = threading.Lock()
        self._cache: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._cache_slots = max(1, int(cache_slots))

    def read(self, kind: SamplingKind, items: list[tuple[SlotView, int, bool]]) -> list[dict | ItemDamage]:
        """For each (slot, step or target frame, newest) item: its arrays (plus '_step',
        '_frame', '_weights' ids), or an ItemDamage."""
        schema, n = self.store.schema, self._n
        steps = [index if kind.mode == "step" else frame_step(index, n) for _, index, _ in items]
        # Arrays that give a step's own rows start where the previous step's rows ended.
        own_rows = kind.mode == "step" and any(schema[a].kind == "append" and schema[a].own_rows for a in kind.arrays)
        try:
            def row_key(view, st):
                return ("steps", view.explorer_id, view.slot, view.generation, st) if st >= 0 else None

            row_keys = [row_key(v, st) for (v, _, _), st in zip(items, steps)]
            before_keys = [row_key(v, st - 1) if own_rows else None for (v, _, _), st in zip(items, steps)]
            rows = {k: self._cached(k) for k in row_keys + before_keys if k}
            missing = {k: (self._array(k[1], k[2], layout.STEPS), k[4]) for k, value in rows.items() if value is None}
            for key, value in zip(missing, _gather(list(missing.values()))):
                rows[key] = value
                if not isinstance(value, BaseException):
                    self._cache_put(key, value)
            out: list[dict | ItemDamage] = []
            # (item, array name or ("pack", pack), zarr array, selection, cache key)
            plan: list[tuple[int, object, zarr.Array, object, tuple | None]] = []
            for i, ((view, index, _), step, row_k, before_k) in enumerate(zip(items, steps, row_keys, before_keys)):
                row, before = rows.get(row_k), rows.get(before_k)
                bad = next((r for r in (row, before) if isinstance(r, BaseException)), None)
                if bad is not None:
                    out.append(ItemDamage(layout.STEPS, damage_reason(bad)))
                    continue
                out.append(self._plan(kind, view, index, step, row, before, i, plan))
            values = _gather([(a, sel) for _, _, a, sel, _ in plan])
            for (i, target, _, _, key), value in zip(plan, values):
                if isinstance(out[i], ItemDamage):
                    continue
                if isinstance(value, BaseException):
                    name = layout.pack_name(target[1]) if isinstance(target, tuple) else target
                    out[i] = ItemDamage(name, damage_reason(value))
                elif isinstance(target, tuple):
                    out[i].update({m: v for m, v in layout.unpack_rows(schema, target[1], value).items()
                                   if m in kind.arrays})
                else:
                    out[i][target] = value
                    if key is not None:
                        self._cache_put(key, value)
        except MemoryStoreError:
            raise
        except Exception as err:
            where = sorted({f"{layout.explorer_name(v.explorer_id)}/{layout.slot_name(v.slot)}" for v, _, _ in items})
            raise MemoryStoreError(f"reading items of {where} failed: {err!r}") from err
        return out

    def _plan(self, kind: SamplingKind, view: SlotView, index: int, step: int, row, before, i: int, plan) -> dict:
        """The item's ids, and its reads appended to plan (slot arrays from the cache if there)."""
        schema, settings, n = self.store.schema, self.store.settings, self._n
        e, s = view.explorer_id, view.slot
        data = {"_step": step, "_frame": index if kind.mode == "window" else -1,
                "_weights": view.begin_weights if row is None else int(row[layout.STEP_WEIGHTS])}
        packs_read: set[str] = set()
        for name in kind.arrays:
            spec = schema[name]
            if spec.pack:
                if spec.pack in packs_read:
                    continue
                packs_read.add(spec.pack)
                target, array = ("pack", spec.pack), self._array(e, s, layout.pack_name(spec.pack))
            else:
                target, array = name, self._array(e, s, name)
            if kind.mode == "window":
                plan.append((i, target, array, layout.frame_rows(settings, index - kind.previous,
                                                                 index + kind.following + 1), None))
            elif spec.kind == "step":
                plan.append((i, target, array, step, None))
            elif spec.kind == "frame":
                plan.append((i, target, array, layout.frame_rows(settings, step * n + 1, (step + 1) * n + 1), None))
            elif spec.kind == "slot":
                key = ("slot", e, s, view.generation, name)
                cached = self._cached(key)
                if cached is not None:
                    data[name] = cached
                else:
                    plan.append((i, target, array, Ellipsis, key))
            else:
                column = layout.append_end_column(schema, spec)
                begin = int(before[column]) if spec.own_rows and before is not None else 0
                plan.append((i, target, array, slice(begin, int(row[column])), None))
        return data

    def _array(self, explorer: int, slot: int, name: str) -> zarr.Array:
        return self.store.reading_array(f"{layout.explorer_name(explorer)}/{layout.slot_name(slot)}/{name}")

    def _cached(self, key: tuple) -> np.ndarray | None:
        with self._lock:
            value = self._cache.get(key)
            if value is not None:
                self._cache.move_to_end(key)
            return value

    def _cache_put(self, key: tuple, value: np.ndarray) -> None:
        with self._lock:
            self._cache[key] = value
            while len(self._cache) > 4 * self._cache_slots:
                self._cache.popitem(last=False)


def _gather(reads: list[tuple[zarr.Array, object]]) -> list:
    """Read every (array, selection) concurrently (chunks decode in zarr's worker threads): the
    values, or for a read whose chunk is damaged the error it raised. Any other error raises."""

    async def gather():
        return await asyncio.gather(*(array._async_array.getitem(selection) for array, selection in reads),
                                    return_exceptions=True)

    values = list(sync(gather())) if reads else []
    for value in values:
        if isinstance(value, BaseException) and not isinstance(value, DAMAGE_ERRORS):
            raise value
    return values
