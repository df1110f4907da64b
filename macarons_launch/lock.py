"""One writer per run folder and per memory: an exclusive lock file beside what it guards.

The lock is an flock(2) on the file, held by the launching process for the whole run: the
kernel releases it when that process ends, however it ends (SIGKILL included), so a lock is
never left held by a dead process of this host. The file records who holds it (pid, host,
start time, command) for the message a second launch gets; a record left behind by a dead
holder is stale and is taken over. A record of another host cannot be checked from here
(flock does not reach across hosts on every file system), so it is refused with the path to
delete once that run is known to be gone. A cleanly finished run removes its lock file.

The lock file is created exclusively and never opened through a symbolic link (a link where
it should be is refused naming it: the record would otherwise overwrite the link's target),
and its record is read from the open file, never from the path again. A record that cannot be
read is never echoed (its size is said, not its bytes: a planted file could hold anything,
terminal escapes included), and what a readable record says is printed as plain text only.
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
from macarons_config.safe_files import UnsafeFileError, open_fd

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
        fd = _open(path, what, key)
        if fd is None:
            continue                      # removed between our two opens: start again
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read(fd)
            os.close(fd)
            raise ConfigError(
                key, f"{what} is in use by {describe(holder)}: one process writes it at a time. "
                     f"Wait for that run to end, or stop it (Ctrl-C or SIGTERM); lock file {path}") from None
        # The file may have been removed (a holder that just finished) between open and flock:
        # a lock on a removed file guards nothing, so start again on the current one.
        if _same_file(fd, path):
            break
        os.close(fd)
    previous = _read(fd)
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


def _open(path: Path, what: str, key: str) -> int | None:
    """The lock file opened for reading and writing: created exclusively when there is none,
    else the one there, never through a link; None when it vanished between the two tries."""
    flags = os.O_RDWR
    try:
        try:
            return open_fd(path, flags | os.O_CREAT | os.O_EXCL, what=f"the lock file of {what}")
        except FileExistsError:
            try:
                return open_fd(path, flags, what=f"the lock file of {what}")
            except FileNotFoundError:
                return None
    except UnsafeFileError as error:
        raise ConfigError(key, str(error)) from None
    except OSError as error:
        raise ConfigError(key, f"the lock file {path} of {what} cannot be opened ({error.strerror})") from None


def describe(record: dict | None) -> str:
    """'pid P on host H (since T: command)' from a lock record, as plain printable text."""
    if not record:
        return "another process (its lock file names no holder yet)"
    if record.get("unreadable") is not None:
        return f"another process (its lock record, {record['unreadable']} bytes, cannot be read)"
    since = f" since {_plain(record['started'], 40)}" if record.get("started") else ""
    command = f", `{_plain(record['command'], 200)}`" if record.get("command") else ""
    return f"pid {_plain(record.get('pid'), 20)} on host {_plain(record.get('host'), 80)}{since}{command}"


def _plain(value, limit: int) -> str:
    """`value` as text of printable characters only, cut to `limit` (a record is anyone's text)."""
    text = "".join(c if c.isprintable() else "?" for c in str(value))
    return text if len(text) <= limit else text[:limit] + "..."


# A record is one JSON line of a few hundred bytes; more is not a record of ours.
_MOST = 1 << 16


def _read(fd: int) -> dict | None:
    """The record of the open lock file (None: empty); an unreadable one as {"unreadable": its
    size}, its content never kept."""
    data = os.pread(fd, _MOST + 1, 0)
    if not data.strip():
        return None
    try:
        record = json.loads(data.decode()) if len(data) <= _MOST else None
    except ValueError:
        record = None
    if not isinstance(record, dict):
        return {"pid": None, "host": None, "unreadable": os.fstat(fd).st_size}
    return record


def _same_file(fd: int, path: Path) -> bool:
    try:
        here, there = os.fstat(fd), os.lstat(path)
    except FileNotFoundError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)
