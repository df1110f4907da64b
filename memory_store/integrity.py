"""Telling damaged data from data: strict chunk reads and what a damaged chunk is called.

The writer ends every chunk with a crc32c checksum, which zarr verifies on every read (a
flipped byte or a truncated file raises), and stores every chunk it writes, zeros too
(layout.ARRAY_CONFIG). zarr itself reads a chunk that is not there as the fill value, so a
deleted chunk file would come back as zeros; readers go through StrictChunkStore instead,
which raises MissingChunkError for it. Readers only read committed rows, whose chunks were
all written: a missing one is damage.
"""

from __future__ import annotations

import logging
import re
import threading
from dataclasses import dataclass

from zarr.storage import WrapperStore

from memory_store import layout
from memory_store.errors import DamagedStoreError

# zarr 3's default chunk key encoding: "<array path>/c/<i>/<j>/..."; metadata is "zarr.json".
_CHUNK_KEY = re.compile(r"(?:^|/)c(?:/\d+)+$")


def is_chunk_key(key: str) -> bool:
    return bool(_CHUNK_KEY.search(key))


class MissingChunkError(DamagedStoreError):
    """A chunk under committed rows is not in the store; `key` is its store key."""

    def __init__(self, key: str):
        super().__init__(f"chunk {key} is missing")
        self.key = key


class StrictChunkStore(WrapperStore):
    """A read view of a zarr store in which a missing chunk raises MissingChunkError
    instead of reading as the fill value. Metadata reads are untouched."""

    async def get(self, key, prototype, byte_range=None):
        value = await self._store.get(key, prototype, byte_range)
        if value is None and is_chunk_key(key):
            raise MissingChunkError(key)
        return value

    async def get_partial_values(self, prototype, key_ranges):
        key_ranges = list(key_ranges)
        values = await self._store.get_partial_values(prototype, key_ranges)
        for (key, _), value in zip(key_ranges, values):
            if value is None and is_chunk_key(key):
                raise MissingChunkError(key)
        return values


# What reading a stored chunk raises when the chunk itself is bad: missing (above), a
# checksum mismatch (zarr's crc32c raises ValueError), or a codec failing on the bytes.
DAMAGE_ERRORS = (DamagedStoreError, ValueError, RuntimeError, OSError)


def damage_reason(error: BaseException, chunk: str | None = None) -> str:
    """What is wrong with a chunk whose read raised `error` ("chunk <key> is missing", ...);
    chunk: its key, when the caller knows it."""
    where = chunk or getattr(error, "key", None)
    subject = f"chunk {where}" if where else "a chunk"
    if isinstance(error, MissingChunkError):
        return f"{subject} is missing"
    if isinstance(error, ValueError) and "checksum" in str(error):
        return f"{subject} fails its crc32c checksum (altered or truncated)"
    return f"{subject} does not decode ({error!r})"


@dataclass(frozen=True)
class RefusedItem:
    """An item the sampler refused because a chunk it needs is missing or damaged.

    kind: the sampling kind; step: its NBV step (a window's target frame's step, -1 for
    frame 0); frame: a window's target frame (-1 in mode step); array: the stored array whose
    chunk is bad; reason: what is wrong with it.
    """

    kind: str
    explorer_id: int
    trajectory: int
    slot: int
    generation: int
    step: int
    frame: int
    array: str
    reason: str

    def describe(self) -> str:
        frame = f" frame {self.frame}" if self.frame >= 0 else ""
        return (f"explorer {self.explorer_id} trajectory {self.trajectory} step {self.step}{frame} "
                f"({layout.explorer_name(self.explorer_id)}/{layout.slot_name(self.slot)}, kind {self.kind!r}): "
                f"{self.array}: {self.reason}")


class RefusedItems:
    """What a sampler refused as damaged: every refusal counted (`refusals`), each distinct
    item kept (`items`) and logged once, as a warning naming it; `accepted` counts the items
    read and kept beside them, so that a caller can tell a memory with one bad chunk among many
    from one where nearly every draw is refused."""

    def __init__(self, logger: logging.Logger):
        self._logger = logger
        self._lock = threading.Lock()
        self._items: dict[tuple, RefusedItem] = {}
        self.refusals = 0
        self.accepted = 0

    @staticmethod
    def key(kind: str, view, index: int) -> tuple:
        return kind, view.explorer_id, view.slot, view.generation, index

    def known(self, key: tuple) -> bool:
        """Whether the item was refused before (it is then refused again without a read)."""
        with self._lock:
            if key in self._items:
                self.refusals += 1
                return True
            return False

    def accept(self, count: int) -> None:
        """`count` items were read and found whole."""
        with self._lock:
            self.accepted += count

    def refuse(self, key: tuple, item: RefusedItem) -> None:
        with self._lock:
            self.refusals += 1
            new = key not in self._items
            self._items.setdefault(key, item)
        if new:
            self._logger.warning("memory: refused a damaged item, %s", item.describe())

    @property
    def items(self) -> list[RefusedItem]:
        with self._lock:
            return list(self._items.values())

    def summary(self, listed: int = 20) -> dict:
        """For a learner's status and summary: counts and the first `listed` items named."""
        items = self.items
        return {"refusals": self.refusals, "accepted": self.accepted, "items": len(items),
                "named": [i.describe() for i in items[:listed]]}
