"""One writer per run folder and per memory, across processes: a second launch is refused with
the holder named (pid, host); a lock left by a process that died is taken over; a record of
another host is refused with the file to delete."""

import json
import os
import signal
import socket
import subprocess
import sys

import pytest

from macarons_config.errors import ConfigError
from macarons_launch.tasks import EXIT_BAD_CONFIG
from macarons_launch.lock import RUN_LOCK, acquire, memory_lock_path
from macarons_launch.run_folder import Claim

from system_config import ROOT, make_run, snapshot

HOLD = """
import sys
from macarons_launch.lock import acquire
held = [acquire(path, "it", "run_dir") for path in sys.argv[1:]]
print("held", flush=True)
sys.stdin.read()
"""


@pytest.fixture
def holder():
    """Start a process that takes the given locks and keeps them until killed."""
    started = []

    def start(*paths):
        process = subprocess.Popen([sys.executable, "-c", HOLD, *map(str, paths)], cwd=ROOT, text=True,
                                   stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert process.stdout.readline().strip() == "held"
        started.append(process)
        return process

    yield start
    for process in started:
        process.kill()
        process.wait()


def launch(*args):
    return subprocess.run([sys.executable, "launch.py", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def test_a_second_writer_of_a_run_folder_or_of_its_memory_is_refused(tmp_path, holder):
    run = make_run(tmp_path / "run")
    first = holder(run / RUN_LOCK, memory_lock_path(str(run / "memory.zarr")))
    before = snapshot(run)
    done = launch(f"resume={run}", "budget.trajectories=2")
    assert done.returncode == EXIT_BAD_CONFIG, done.stderr[-2000:]
    assert f"run folder {run} is in use by pid {first.pid} on host {socket.gethostname()}" in done.stderr
    assert snapshot(run) == before
    # Another run folder writing the same memory.
    other = tmp_path / "other"
    done = launch("preset=tiny", "explorer.steps=3", f"memory.url={run / 'memory.zarr'}", f"run_dir={other}")
    assert done.returncode == EXIT_BAD_CONFIG, done.stderr[-2000:]
    assert f"memory {run / 'memory.zarr'} is in use by pid {first.pid}" in done.stderr
    assert not other.exists() and snapshot(run) == before


def test_the_lock_of_a_dead_process_is_taken_over_and_said(tmp_path, holder):
    path = tmp_path / RUN_LOCK
    dead = holder(path)
    os.kill(dead.pid, signal.SIGKILL)
    dead.wait()
    assert json.loads(path.read_text())["pid"] == dead.pid          # left behind
    claim = Claim(tmp_path, None, "resume")
    assert claim.locks[0].previous["pid"] == dead.pid
    lines = claim.accept()
    assert any(f"took over the lock of pid {dead.pid}" in line for line in lines)
    assert json.loads(path.read_text())["pid"] == os.getpid()
    with pytest.raises(ConfigError, match=f"in use by pid {os.getpid()}"):
        acquire(path, "run folder x", "resume")                   # held: even this process is refused
    claim.release()
    assert not path.exists()


def test_a_record_of_another_host_is_refused_with_the_file_to_delete(tmp_path):
    path = tmp_path / RUN_LOCK
    path.write_text(json.dumps({"pid": 1234, "host": "elsewhere", "started": "2026-01-01T00:00:00"}))
    with pytest.raises(ConfigError) as error:
        acquire(path, f"run folder {tmp_path}", "resume")
    assert "pid 1234 on host elsewhere" in str(error.value) and f"delete {path}" in str(error.value)
    assert json.loads(path.read_text())["host"] == "elsewhere"         # left for its owner


def test_a_refused_claim_removes_the_folders_it_made(tmp_path, holder):
    memory = tmp_path / "shared" / "memory.zarr"
    memory.parent.mkdir()
    holder(memory_lock_path(str(memory)))
    with pytest.raises(ConfigError, match="memory"):
        Claim(tmp_path / "new" / "run", str(memory), "run_dir")
    assert not (tmp_path / "new").exists()


# Bytes no console should see from a lock file: text that looks like a record, and a terminal escape.
PLANTED = b'{"pid": 1, "command": "SECRET-TOKEN\x1b[2J' + b"\xff" * 20


@pytest.mark.parametrize("dangling", [False, True])
def test_a_lock_file_that_is_a_link_is_refused_and_its_target_left_alone(tmp_path, dangling):
    victim = tmp_path / "victim"
    if not dangling:
        victim.write_text("precious\n")
    path = tmp_path / RUN_LOCK
    path.symlink_to(victim)
    with pytest.raises(ConfigError) as error:
        acquire(path, f"run folder {tmp_path}", "resume")
    assert f"{path} is a symbolic link" in str(error.value) and "config key 'resume'" in str(error.value)
    assert victim.read_text() == "precious\n" if not dangling else not victim.exists()
    assert path.is_symlink()                                           # refused, not removed either


def test_an_unreadable_lock_record_is_never_echoed(tmp_path, holder):
    # Free (its process gone): taken over, and the console line says so without its bytes.
    path = tmp_path / RUN_LOCK
    path.write_bytes(PLANTED)
    claim = Claim(tmp_path, None, "resume")
    lines = claim.accept()
    assert lines == [f"{path}: took over the lock of another process (its lock record, {len(PLANTED)} bytes, "
                     f"cannot be read), which has ended"]
    claim.release()
    # Held: the refusal names the file and the record's size, none of its bytes.
    held = tmp_path / "held.lock"
    holder(held)
    held.write_bytes(PLANTED)
    with pytest.raises(ConfigError) as error:
        acquire(held, "run folder x", "resume")
    message = str(error.value)
    assert f"its lock record, {len(PLANTED)} bytes, cannot be read" in message and str(held) in message
    assert "SECRET" not in message and "\x1b" not in message and "\ufffd" not in message


def test_a_readable_record_is_shown_as_printable_text_only(tmp_path, holder):
    held = tmp_path / "held.lock"
    holder(held)
    held.write_text(json.dumps({"pid": 7, "host": socket.gethostname(), "command": "run \x1b[2J\x07now"}))
    with pytest.raises(ConfigError) as error:
        acquire(held, "run folder x", "resume")
    assert "pid 7 on host" in str(error.value) and "`run ?[2J?now`" in str(error.value)
