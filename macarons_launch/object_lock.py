"""One writer per memory on an object store: a lease object `<memory>.lock` beside it.

An object store has no flock and no rename; what it has is the conditional PUT. The lock is
taken by creating the object only if it is absent (If-None-Match: *): of two launches, one
PUT succeeds and the other gets 412. The holder renews it every LEASE_S / 4 seconds with a
PUT conditional on the version it last wrote (If-Match: its ETag), from a thread of the
launching process, so it stays held however long the run is, and stops being renewed when
that process ends, SIGKILL included. A lock not renewed for LEASE_S seconds (the store's
LastModified against this host's clock: clocks within seconds of each other, NTP) is stale
and is taken over with a PUT conditional on the stale version's ETag: of two launches taking
over at once, one wins. A cleanly finished run deletes its lock.

If-Match is S3's (AWS since 2024, MinIO, moto); for another fsspec store (gs://, az://) the
lock is created the same way but never renewed nor taken over: a lock left there by a dead
run is refused with the object to delete once that run is known to be gone.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
from datetime import datetime

from macarons_config.errors import ConfigError

FORMAT = "macarons-lock/1"
LEASE_S = 60.0


def object_lock_url(url: str) -> str:
    return f"{str(url).rstrip('/')}.lock"


class ObjectLock:
    """A held lease. path: the lock object's URL; previous: the stale record taken over."""

    def __init__(self, fs, key: str, url: str, body: bytes, etag: str, previous: dict | None):
        self.fs, self.key, self.path, self.previous = fs, key, url, previous
        self.lease_s = float(json.loads(body)["lease_s"])
        self._body, self._etag = body, etag
        self._stop = threading.Event()
        self.lost: str | None = None          # why renewing failed, once it has
        self._thread = None
        if _renewable(fs):
            self._thread = threading.Thread(target=self._renew, name="memory-lock-lease", daemon=True)
            self._thread.start()

    def _renew(self) -> None:
        while not self._stop.wait(self.lease_s / 4):
            try:
                self._etag = _put(self.fs, self.key, self._body, IfMatch=self._etag)
            except Exception as err:  # taken over (412) or the store refuses: say so once, stop renewing
                self.lost = f"{type(err).__name__}: {err}"
                print(f"memory lock {self.path}: could not renew the lease ({self.lost}); another launch "
                      f"may take the memory over once it is {self.lease_s:.0f} s old", file=sys.stderr, flush=True)
                return

    def release(self) -> None:
        """Stop renewing and delete the lock if it is still this launch's. Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        try:
            if self.lost is None and self.fs.info(self.key).get("ETag") == self._etag:
                self.fs.rm_file(self.key)
        except Exception as err:  # noqa: BLE001 - the run is over; a leftover lock is stale in LEASE_S
            print(f"memory lock {self.path}: not deleted ({err!r})", file=sys.stderr, flush=True)


def acquire_object(url: str, what: str, key: str, lease_s: float = LEASE_S) -> ObjectLock:
    """Take the lease of the memory at `url` (an object store URL), or raise ConfigError
    (config key `key`) naming the holder; `what`: what is guarded, for the message."""
    from memory_store.errors import StoreAccessError
    from memory_store.remote import access_error, file_system

    lock_url = object_lock_url(url)
    try:
        fs, path = file_system(lock_url)
        body = _record(lease_s)
        try:
            return ObjectLock(fs, path, lock_url, body, _put(fs, path, body, mode="create"), None)
        except FileExistsError:
            return _take_over(fs, path, lock_url, what, key, lease_s)
    except StoreAccessError as err:
        raise ConfigError(key, str(err)) from err
    except (ConfigError, FileExistsError):
        raise
    except Exception as err:
        raise ConfigError(key, str(access_error(url, err, f"creating its lock {lock_url}"))) from err


def _take_over(fs, path: str, lock_url: str, what: str, key: str, lease_s: float) -> ObjectLock:
    from macarons_launch.lock import describe

    info = fs.info(path)
    holder = _read(fs, path)
    age = time.time() - _timestamp(info.get("LastModified"))
    stale = age > float((holder or {}).get("lease_s") or lease_s)
    if not stale:
        raise ConfigError(key, f"{what} is in use by {describe(holder)}: one launch writes it at a time (its lease "
                               f"was renewed {age:.0f} s ago). Wait for that run to end, or stop it; lock {lock_url}")
    if not _renewable(fs):
        raise ConfigError(key, f"{what} is locked by {describe(holder)}, not renewed for {age:.0f} s; this store "
                               f"cannot take a lock over safely. If that run is gone, delete {lock_url}")
    body = _record(lease_s)
    try:
        etag = _put(fs, path, body, IfMatch=info["ETag"])
    except FileExistsError:  # 412: another launch took it over first
        raise ConfigError(key, f"{what} was just taken over by another launch; lock {lock_url}") from None
    return ObjectLock(fs, path, lock_url, body, etag, holder or {"host": None, "pid": None})


def _renewable(fs) -> bool:
    return "s3" in (fs.protocol if isinstance(fs.protocol, (tuple, list)) else (fs.protocol,))


def _record(lease_s: float) -> bytes:
    return json.dumps({"format": FORMAT, "pid": os.getpid(), "host": socket.gethostname(),
                       "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "command": " ".join(sys.argv),
                       "lease_s": lease_s}).encode()


def _put(fs, path: str, data: bytes, **conditions) -> str:
    """PUT data at path under the given condition (mode="create": If-None-Match: *, IfMatch=etag);
    returns the new ETag. A failed condition raises FileExistsError (s3fs maps 412 to it)."""
    out = fs.pipe_file(path, data, **conditions)
    etag = out.get("ETag") if isinstance(out, dict) else None
    return etag or fs.info(path).get("ETag")


def _read(fs, path: str) -> dict | None:
    try:
        record = json.loads(fs.cat_file(path))
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def _timestamp(value) -> float:
    if isinstance(value, datetime):
        return value.timestamp()
    try:
        return float(value)
    except (TypeError, ValueError):
        return 0.0
