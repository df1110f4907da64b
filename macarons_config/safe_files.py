"""Files the project writes in a run folder or beside a memory, never through a symbolic link.

A run folder may be shared, copied or handed over: whoever can write into it could plant a link
where a run file goes (`run.lock -> ~/.bashrc`), and a plain `open(path, "w")` would then
overwrite the link's target with the run's record. Every such file is therefore opened with
O_NOFOLLOW (the kernel refuses a link as the last component, with no window between a check
and the open), created with O_EXCL where it is new (a temporary file of a random name: nothing
planted in advance can be there), and must be a regular file (a FIFO would block the run). A
file replaced atomically is renamed over its old name: rename(2) replaces a link itself, never
its target, and a link found there beforehand is refused, not replaced, so that the run says
what it found. Folders the run makes are refused when they are links (`checkpoints -> /etc`).

UnsafeFileError names the file in one line; the launch layer turns it into exit status 2.
Standard library only, so that every room may write its files this way.
"""

from __future__ import annotations

import errno
import os
import secrets
import stat
from contextlib import contextmanager
from pathlib import Path

# os.open flags of each open() mode this module serves; O_NOFOLLOW and O_CLOEXEC come on top.
_MODES = {
    "r": os.O_RDONLY, "rb": os.O_RDONLY,
    "r+": os.O_RDWR, "r+b": os.O_RDWR,
    "a": os.O_WRONLY | os.O_APPEND | os.O_CREAT, "ab": os.O_WRONLY | os.O_APPEND | os.O_CREAT,
    "w": os.O_WRONLY | os.O_TRUNC | os.O_CREAT, "wb": os.O_WRONLY | os.O_TRUNC | os.O_CREAT,
    "x": os.O_WRONLY | os.O_CREAT | os.O_EXCL, "xb": os.O_WRONLY | os.O_CREAT | os.O_EXCL,
}


class UnsafeFileError(ValueError):
    """A file the project would write, read as its own record or lock, is a symbolic link or not
    a regular file (the message names it and what it is)."""


def refuse_link(path: str | Path, what: str = "") -> None:
    """UnsafeFileError if `path` is a symbolic link (a missing path is fine). `what`: what the
    file is, for the message ("the run's lock file")."""
    path = Path(path)
    if path.is_symlink():
        raise UnsafeFileError(f"{path} is a symbolic link{_what(what)}: a run writes its own files only, never "
                              f"through a link (remove it, or use another run folder)")


def open_fd(path: str | Path, flags: int, mode: int = 0o644, what: str = "") -> int:
    """os.open(path, flags) that refuses a symbolic link (O_NOFOLLOW) and anything but a regular
    file (UnsafeFileError); other OSErrors (missing, no permission, disk full) go through."""
    path = Path(path)
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        info = None
    if info is not None and stat.S_ISLNK(info.st_mode):
        refuse_link(path, what)
    if info is not None and not stat.S_ISREG(info.st_mode):
        # Checked before the open: opening a FIFO for writing blocks until someone reads it.
        raise UnsafeFileError(f"{path} is not a regular file{_what(what)}: refused")
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC, mode)
    except OSError as error:
        if error.errno == errno.ELOOP:        # a link planted between the lstat and the open
            refuse_link(path, what)
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise UnsafeFileError(f"{path} is not a regular file{_what(what)}: refused")
    return fd


def open_file(path: str | Path, mode: str = "r", what: str = "", **options):
    """open(path, mode) through open_fd: never through a link. `mode` is one of r, r+, a, w, x,
    each also with b; `options` go to os.fdopen (newline=, encoding=)."""
    if mode not in _MODES:
        raise ValueError(f"open_file: mode {mode!r} is not one of {sorted(_MODES)}")
    fd = open_fd(path, _MODES[mode], what=what)
    try:
        return os.fdopen(fd, mode, **options)
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: str | Path, what: str = "") -> bytes:
    with open_file(path, "rb", what=what) as handle:
        return handle.read()


def read_text(path: str | Path, what: str = "") -> str:
    return read_bytes(path, what).decode()


@contextmanager
def atomic_writer(path: str | Path, binary: bool = False, what: str = "", **options):
    """Yields a file to write `path`'s new content into; at a clean exit it is flushed, synced
    and renamed over `path` (a reader sees the old content or the new, never a mix); on an
    error (disk full included) the temporary file is removed and the error goes on. A link at
    `path` or at its folder is refused before anything is written."""
    path = Path(path)
    refuse_link(path, what)
    refuse_link(path.parent, f"the folder of {path.name}")
    # A random name created exclusively: no file or link can have been planted there.
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = open_fd(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, what=what)
    try:
        with os.fdopen(fd, "wb" if binary else "w", **options) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def write_atomic(path: str | Path, data: str | bytes, what: str = "") -> Path:
    """`path` replaced by `data` atomically (atomic_writer)."""
    with atomic_writer(path, binary=isinstance(data, bytes), what=what) as handle:
        handle.write(data)
    return Path(path)


def write_new(path: str | Path, data: str | bytes, what: str = "") -> Path:
    """`path` created with `data` (O_EXCL: FileExistsError if anything, a link included, is
    there already); a partly written file is removed."""
    path = Path(path)
    refuse_link(path.parent, f"the folder of {path.name}")
    fd = open_fd(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, what=what)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data.encode() if isinstance(data, str) else data)
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return path


def make_folder(path: str | Path, what: str = "") -> Path:
    """`path` as a folder (its parents made as needed); UnsafeFileError if it is a link, before
    and after it is made (so that nothing is written into a folder a link stands for)."""
    path = Path(path)
    refuse_link(path, what)
    path.mkdir(parents=True, exist_ok=True)
    refuse_link(path, what)
    return path


def _what(what: str) -> str:
    return f" ({what})" if what else ""
