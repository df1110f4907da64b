"""Creating and opening a memory store: the stamp, its comparison with the run, explorer groups."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.abc.store import Store
from zarr.storage import LocalStore

from memory_store import layout
from memory_store.errors import DamagedStoreError, NotAStoreError, StoreMismatchError
from memory_store.integrity import StrictChunkStore, damage_reason
from memory_store.remote import access_error, remote_store
from memory_store.schema import (
    LAYOUT_VERSION,
    Schema,
    StoreSettings,
    differences,
    schema_differences,
)

StoreURL = str | Path | Store


def _describe(url: StoreURL) -> str:
    return str(url) if not isinstance(url, Store) else f"<{type(url).__name__}>"


def _resolve(url: StoreURL, read_only: bool) -> Store:
    """A zarr store for a URL: local paths (the default) get a LocalStore (atomic writes),
    other URLs an FsspecStore (memory_store/remote.py)."""
    if isinstance(url, Store):
        return url
    text = os.fspath(url)
    if "://" not in text:
        return LocalStore(text, read_only=read_only)
    if text.startswith("file://"):
        # fsspec's local file system writes in place; LocalStore replaces files atomically,
        # which readers of a live store rely on.
        return LocalStore(text[len("file://"):], read_only=read_only)
    return remote_store(text, read_only)


def _remote(store: Store) -> bool:
    return not isinstance(store, LocalStore) and hasattr(store, "fs")


def _probe(url: StoreURL, store: Store) -> bool:
    """Whether the store holds a zarr group at its root, asking an object store once, so
    that an endpoint, bucket or credentials that refuse requests raise StoreAccessError here
    rather than as damage or as 'no store' further on."""
    if not _remote(store):
        return True
    try:
        return bool(zarr.core.sync.sync(store.exists("zarr.json")))
    except Exception as err:
        raise access_error(_describe(url), err, "reading zarr.json") from err


def _occupied(url: StoreURL, store: Store) -> bool:
    """Whether anything at all is stored under the store's root (an object store's prefix)."""
    try:
        return not zarr.core.sync.sync(store.is_empty(""))
    except Exception as err:
        raise access_error(_describe(url), err, "listing the prefix") from err


class MemoryStore:
    """An opened memory store. Cheap to open; reopen it in every process that uses it.

    url: what it was opened from; schema, settings: what it is stamped with; root: the zarr group.
    """

    def __init__(self, url: StoreURL, root: zarr.Group, schema: Schema, settings: StoreSettings):
        self.url = url
        self.root = root
        self.schema = schema
        self.settings = settings
        # Reads go through it: a chunk missing under committed rows raises instead of
        # reading as zeros (memory_store/integrity.py).
        self._strict = StrictChunkStore(root.store)
        # Arrays opened for reading, once each (reading_array): an array's metadata never
        # changes, and a sampler reads the commit tables before and after every batch.
        self._read_arrays: dict[str, zarr.Array] = {}

    # ---- creation and opening -------------------------------------------------------------
    @classmethod
    def create(cls, url: StoreURL, schema: Schema, settings: StoreSettings, overwrite: bool = False) -> "MemoryStore":
        """Make a new, empty store at url. Refuses a non-empty location unless overwrite."""
        store = _resolve(url, read_only=False)
        there = NotAStoreError(f"cannot create a memory store at {_describe(url)}: something is already there "
                               f"(open it with MemoryStore.open, or pass overwrite=True to replace it)")
        if _remote(store) and not overwrite and _occupied(url, store):
            raise there
        stamp = {"layout_version": LAYOUT_VERSION, "schema": schema.to_json(), "settings": settings.to_json()}
        try:
            # The stamp goes with the root's metadata: one PUT on an object store.
            root = zarr.open_group(store, mode="w" if overwrite else "w-", zarr_format=3,
                                   attributes={layout.STAMP_KEY: stamp})
        except (FileExistsError, zarr.errors.ContainsGroupError, zarr.errors.ContainsArrayError) as err:
            raise there from err
        except Exception as err:
            if not _remote(store):
                raise
            raise access_error(_describe(url), err, "writing zarr.json") from err
        return cls(url, root, schema, settings)

    @classmethod
    def open(
        cls,
        url: StoreURL,
        expected_schema: Schema | None = None,
        expected_settings: StoreSettings | None = None,
        read_only: bool = False,
    ) -> "MemoryStore":
        """Open an existing store; refuse it, listing every difference, if it does not match."""
        where = _describe(url)
        store = _resolve(url, read_only=read_only)
        if isinstance(store, LocalStore) and not Path(store.root).exists():
            raise NotAStoreError(f"no memory store at {where}: the path does not exist")
        if not _probe(url, store):
            raise NotAStoreError(f"no memory store at {where}: no zarr group there (no zarr.json)")
        try:
            root = zarr.open_group(store, mode="r" if read_only else "r+", zarr_format=3)
            stamp = root.attrs.get(layout.STAMP_KEY)
        except (FileNotFoundError, zarr.errors.GroupNotFoundError, KeyError) as err:
            raise NotAStoreError(f"no memory store at {where}: no zarr group there ({err})") from err
        except Exception as err:  # a corrupt zarr.json surfaces as many different errors
            raise DamagedStoreError(
                f"memory store at {where} is damaged: its root metadata cannot be read ({err!r})") from err
        if stamp is None:
            raise NotAStoreError(f"{where} is a zarr group but not a memory store (no '{layout.STAMP_KEY}' attribute)")
        try:
            layout_version = int(stamp["layout_version"])
            schema = Schema.from_json(stamp["schema"])
            settings = StoreSettings.from_json(stamp["settings"])
        except Exception as err:
            raise DamagedStoreError(
                f"memory store at {where} is damaged: its stamp cannot be parsed ({err!r})") from err
        diffs: list[str] = []
        if layout_version != LAYOUT_VERSION:
            diffs.append(f"layout_version: store has {layout_version}, this code writes {LAYOUT_VERSION}")
        if expected_schema is not None:
            diffs.extend(schema_differences(schema, expected_schema))
        if expected_settings is not None:
            diffs.extend(differences(settings.to_json(), expected_settings.to_json(), "settings"))
        if diffs:
            raise StoreMismatchError(where, diffs)
        return cls(url, root, schema, settings)

    @classmethod
    def open_or_create(cls, url: StoreURL, schema: Schema, settings: StoreSettings) -> "MemoryStore":
        """Open the store at url if there is one (it must match), else create it."""
        try:
            return cls.open(url, schema, settings)
        except NotAStoreError:
            if (isinstance(url, (str, Path)) and "://" not in os.fspath(url)
                    and Path(url).exists() and any(Path(url).iterdir())):
                raise
            return cls.create(url, schema, settings)  # refuses an object store prefix holding anything

    # ---- navigation -------------------------------------------------------------------------
    def explorer_ids(self) -> list[int]:
        """Explorers that have a group in the store, sorted. One listing of the root, no
        metadata read: cheap to poll, and a group a writer is creating right now is listed
        (read_commit_table(missing_ok=True) tells it has no commit table yet)."""
        async def names():
            return [name async for name in self.root.store.list_dir(self.root.path)]

        ids = (layout.parse_explorer_name(name) for name in zarr.core.sync.sync(names()))
        return sorted(i for i in ids if i is not None)

    def explorer_group(self, explorer_id: int) -> zarr.Group:
        name = layout.explorer_name(explorer_id)
        try:
            return zarr.open_group(self.root.store, path=f"{self._prefix}{name}", mode="r")
        except Exception as err:
            raise DamagedStoreError(
                f"memory store at {_describe(self.url)}: group {name} cannot be opened ({err!r})") from err

    @property
    def _prefix(self) -> str:
        path = self.root.path
        return f"{path}/" if path else ""

    def open_array(self, path: str, mode: str = "r") -> zarr.Array:
        """Open the array at path (relative to the root) with a clear error if it is missing or
        damaged. Opened for reading ("r"), a chunk missing from the store raises
        MissingChunkError when read, where zarr would return the fill value."""
        store = self._strict if mode == "r" else self.root.store
        try:
            with layout.quiet_numcodecs():
                return zarr.open_array(store, path=f"{self._prefix}{path}", mode=mode, zarr_format=3)
        except Exception as err:
            raise DamagedStoreError(
                f"memory store at {_describe(self.url)}: array {path} cannot be opened ({err!r})") from err

    def reading_array(self, path: str) -> zarr.Array:
        """open_array(path) for reading, opened once per store: an array's metadata (shape,
        chunks, codecs) is fixed by the schema and reads fetch chunks anew, so the handle stays
        valid (opening costs about as much as reading a small chunk)."""
        array = self._read_arrays.get(path)
        if array is None:
            array = self._read_arrays[path] = self.open_array(path)
        return array

    def location(self, path: str) -> str:
        """Where the object at path (relative to the root) lies: a file for a local store."""
        if isinstance(self.root.store, LocalStore):
            return str(Path(self.root.store.root) / f"{self._prefix}{path}")
        return f"{_describe(self.url)}/{self._prefix}{path}"

    def unreadable(self, array: zarr.Array, array_path: str, error: BaseException) -> DamagedStoreError:
        """The error for `array` (at array_path), read whole and one chunk (the commit table),
        whose chunk cannot be read: names the chunk's file and what is wrong with it."""
        key = array.metadata.encode_chunk_key((0,) * array.ndim)
        return DamagedStoreError(
            f"memory store at {_describe(self.url)} is damaged: {array_path} cannot be read: "
            f"{damage_reason(error, key)} (file {self.location(f'{array_path}/{key}')})")

    def read_commit_table(self, explorer_id: int, missing_ok: bool = False) -> np.ndarray | None:
        """(K + 1, 5) int64: the commit markers of one explorer's K slots (never-used slots have
        trajectory -1), then its totals row (see layout). missing_ok: None while the explorer's
        writer has not created it yet (else that raises DamagedStoreError)."""
        path = f"{layout.explorer_name(explorer_id)}/{layout.COMMIT}"
        if (missing_ok and path not in self._read_arrays
                and not zarr.core.sync.sync(self.root.store.exists(f"{self._prefix}{path}/zarr.json"))):
            return None
        array = self.reading_array(path)
        try:
            table = array[...]
        except Exception as err:
            raise self.unreadable(array, path, err) from err
        if table.shape != (self.settings.slots_per_explorer + 1, layout.COMMIT_COLUMNS):
            raise DamagedStoreError(f"memory store at {_describe(self.url)}: {path} has shape {table.shape}")
        return table

    def stats(self, with_bytes: bool = True) -> dict[int, "ExplorerStats"]:
        """Trajectories, committed steps and stored bytes per explorer. with_bytes=False leaves
        stored_bytes None: counts alone read one commit table per explorer, bytes walk the
        store's objects."""
        out = {}
        for explorer in self.explorer_ids():
            table = self.read_commit_table(explorer)
            totals, table = table[-1], table[:-1]
            used = table[:, layout.TRAJECTORY] >= 0
            out[explorer] = ExplorerStats(
                explorer_id=explorer,
                trajectories=int(used.sum()),
                complete_trajectories=int((used & (table[:, layout.COMPLETE] == 1)).sum()),
                committed_steps=int(table[used, layout.COMMITTED].sum()),
                newest_trajectory=int(table[:, layout.TRAJECTORY].max()),
                inserted_steps=int(totals[layout.TOTAL_STEPS]),
                stored_bytes=self.stored_bytes(layout.explorer_name(explorer)) if with_bytes else None,
            )
        return out

    def stored_bytes(self, prefix: str = "") -> int:
        """Bytes of every stored object under prefix (the whole store by default)."""
        store = self.root.store
        if _remote(store):  # one listing of the prefix, where zarr would ask for each object's size
            where = f"{store.path}/{self._prefix}{prefix}".rstrip("/")
            try:
                return int(zarr.core.sync.sync(store.fs._du(where, total=True)))
            except FileNotFoundError:
                return 0
        try:
            return int(zarr.core.sync.sync(store.getsize_prefix(f"{self._prefix}{prefix}")))
        except Exception:
            if isinstance(self.root.store, LocalStore):
                base = Path(self.root.store.root) / self._prefix / prefix
                return sum(p.stat().st_size for p in base.rglob("*") if p.is_file())
            raise


@dataclass(frozen=True)
class ExplorerStats:
    """What one explorer holds in the store (retention: at most K trajectories).

    committed_steps: over the trajectories kept; inserted_steps: ever committed, dropped included.
    """

    explorer_id: int
    trajectories: int
    complete_trajectories: int
    committed_steps: int
    newest_trajectory: int
    inserted_steps: int
    stored_bytes: int | None

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)
