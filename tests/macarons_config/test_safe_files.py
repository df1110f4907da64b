"""Writes that never follow a symbolic link (macarons_config.safe_files): each way of writing a
file refuses a link at its path or a folder that is a link, leaves the link's target byte for
byte as it was and leaves no temporary file; a failed atomic write keeps the old content."""

import os
import threading

import pytest

from macarons_config.safe_files import (UnsafeFileError, atomic_writer, make_folder, open_file, read_text,
                                        write_atomic, write_new)

WRITES = {
    "write_atomic": lambda path: write_atomic(path, "record"),
    "write_atomic bytes": lambda path: write_atomic(path, b"record"),
    "write_new": lambda path: write_new(path, "record"),
    "append": lambda path: open_file(path, "a").close(),
    "truncate": lambda path: open_file(path, "w").close(),
    "update": lambda path: open_file(path, "r+b").close(),
    "read": lambda path: read_text(path),
}


def _planted(tmp_path, dangling=False):
    victim = tmp_path / "elsewhere" / "victim"
    victim.parent.mkdir()
    if not dangling:
        victim.write_text("precious\n")
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "run_state.json").symlink_to(victim)
    return folder, victim


@pytest.mark.parametrize("write", sorted(WRITES))
@pytest.mark.parametrize("dangling", [False, True])
def test_every_write_refuses_a_link_and_leaves_its_target_alone(tmp_path, write, dangling):
    folder, victim = _planted(tmp_path, dangling)
    link = folder / "run_state.json"
    with pytest.raises(UnsafeFileError) as error:
        WRITES[write](link)
    assert str(error.value).startswith(f"{link} is a symbolic link")
    assert (victim.read_text() == "precious\n") if not dangling else not victim.exists()
    assert sorted(os.listdir(folder)) == ["run_state.json"] and link.is_symlink()


def test_a_folder_that_is_a_link_is_refused_before_anything_is_written_into_it(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoints").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(UnsafeFileError, match="checkpoints is a symbolic link"):
        make_folder(run / "checkpoints")
    with pytest.raises(UnsafeFileError, match="checkpoints is a symbolic link"):
        write_atomic(run / "checkpoints" / "latest.pt", b"weights")
    assert os.listdir(elsewhere) == []


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "summary.json"
    os.mkfifo(fifo)
    done = []
    thread = threading.Thread(target=lambda: done.append(pytest.raises(UnsafeFileError, open_file, fifo, "a")),
                              daemon=True)
    thread.start()
    thread.join(5)
    assert done and "is not a regular file" in str(done[0].value)


def test_an_atomic_write_replaces_the_content_or_keeps_the_old_one(tmp_path):
    path = tmp_path / "summary.json"
    write_atomic(path, "old")
    with pytest.raises(OSError, match="No space left"):
        with atomic_writer(path) as handle:
            handle.write("half of the new")
            raise OSError(28, "No space left on device")
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["summary.json"]
    write_atomic(path, "new")
    assert path.read_text() == "new" and os.listdir(tmp_path) == ["summary.json"]
    assert oct(path.stat().st_mode & 0o777) == oct(0o644 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
