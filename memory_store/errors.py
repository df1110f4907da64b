"""The memory store's own error types, so callers never see a traceback from deep inside zarr."""

from __future__ import annotations


class MemoryStoreError(Exception):
    """Base class of every error raised by the memory store."""


class NotAStoreError(MemoryStoreError):
    """The URL holds nothing, or something that is not a MACARONS memory store."""


class DamagedStoreError(MemoryStoreError):
    """The URL holds a memory store whose metadata or data cannot be read back."""


class StoreMismatchError(MemoryStoreError):
    """The store was made with another schema or other settings than the run's.

    `differences` lists one human-readable line per differing field.
    """

    def __init__(self, url: str, differences: list[str]):
        lines = "\n  ".join(differences)
        super().__init__(
            f"memory store at {url} does not match this run's configuration "
            f"({len(differences)} difference(s)):\n  {lines}"
        )
        self.url = url
        self.differences = tuple(differences)


class RecordError(MemoryStoreError, ValueError):
    """A record handed to the writer does not fit the schema; nothing was written."""


class WriterStateError(MemoryStoreError, RuntimeError):
    """A writer call out of order (a step without an open trajectory, a step index skipped...)."""


class SampleTimeout(MemoryStoreError, TimeoutError):
    """The sampler could not fill a batch within its time bound (usually: nothing committed yet)."""


class StoreAccessError(MemoryStoreError):
    """The store's URL cannot be used: no library serves it, or its endpoint, bucket or
    credentials refuse every request. Nothing was read or written. `url`: the URL."""

    def __init__(self, url: str, reason: str):
        super().__init__(f"cannot use the memory store at {url}: {reason}")
        self.url = url
