"""One writer per run folder and per memory: an exclusive lock file beside what it guards.

The lock is an flock(2) on the file, held by the launching process for the whole run: the
kernel releases it when that process ends, however it ends (SIGKILL included), so a lock is
never left held by a dead process of this host. The file records who holds it (pid, host,
start time, command) for the message a second launch gets; a record left behind by a dead
holder is stale and is taken over. A record of another host cannot be checked from here
(flock does not reach across hosts on every file system), so it is refused with the path to
delete once that run is known to be gone. A cleanly finished run removes its lock file.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from macarons_config.errors import ConfigError

RUN_LOCK = "run.lock"
FORMAT = "macarons-lock/1"


@dataclass
class Lock:
    """A held lock. path: the lock file; previous: the stale record it took over, if any."""

    path: Path
    fd: int
    previous: dict | None = None

    def release(self) -> None:
        """Remove the lock file (while still holding it, so that no one else's is removed), then
        let it go. Idempotent."""
        if self.fd < 0:
            return
        try:
            if _same_file(self.fd, self.path):
                self.path.unlink()
        finally:
            os.close(self.fd)
            self.fd = -1


def memory_lock_path(url: str) -> Path | None:
    """The lock file of a memory: beside it, `<memory>.lock`; None for a memory that is not a
    local folder (an object store URL: nothing on this host can lock it)."""
    text = str(url)
    if text.startswith("file://"):
        text = text[len("file://"):]
    elif "://" in text:
        return None
    path = Path(text).expanduser().resolve()
    return path.with_name(path.name + ".lock")


def acquire(path: Path, what: str, key: str) -> Lock:
    """Take the lock at `path` for this process, or raise ConfigError (config key `key`) naming
    the holder. `what` says what is guarded, for the message ("run folder /x")."""
    path = Path(path)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read(path)
            os.close(fd)
            raise ConfigError(
                key, f"{what} is in use by {describe(holder)}: one process writes it at a time. "
                     f"Wait for that run to end, or stop it (Ctrl-C or SIGTERM); lock file {path}") from None
        # The file may have been removed (a holder that just finished) between open and flock:
        # a lock on a removed file guards nothing, so start again on the current one.
        if _same_file(fd, path):
            break
        os.close(fd)
    previous = _read(path)
    # flock is authoritative on this host: a record of this host (or a torn one) whose lock was
    # free was left by a process that has ended.
    if previous and previous.get("host") not in (None, socket.gethostname()):
        os.close(fd)
        raise ConfigError(key, f"{what} is locked by {describe(previous)}, another host: this host cannot tell "
                               f"whether it still runs. If it does not, delete {path}")
    record = {"format": FORMAT, "pid": os.getpid(), "host": socket.gethostname(),
              "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "command": " ".join(sys.argv)}
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps(record).encode(), 0)
    os.fsync(fd)
    return Lock(path, fd, previous or None)


def describe(record: dict | None) -> str:
    """'pid P on host H (since T: command)' from a lock record."""
    if not record:
        return "another process (its lock file names no holder yet)"
    since = f" since {record['started']}" if record.get("started") else ""
    command = f", `{record['command']}`" if record.get("command") else ""
    return f"pid {record.get('pid')} on host {record.get('host')}{since}{command}"


def _read(path: Path) -> dict | None:
    try:
        text = path.read_text()
    except OSError:
        return None
    try:
        record = json.loads(text) if text.strip() else None
    except ValueError:
        return {"pid": None, "host": None, "command": f"(unreadable lock record {text[:80]!r})"}
    return record if isinstance(record, dict) else None


def _same_file(fd: int, path: Path) -> bool:
    try:
        here, there = os.fstat(fd), os.stat(path)
    except FileNotFoundError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)
