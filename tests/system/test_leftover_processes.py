"""What a dead session of a run folder left running (Ray's agents outlive a SIGKILLed driver by a
minute or more) is stopped by the next launch of that folder, and nothing else: processes are
known by the pid and start time recorded in the run folder, never by name."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

from macarons_launch.processes import FORMAT, RECORD, ProcessRecord, boot_id, descendants, stop_leftovers

from background_run import UNTIL_STOPPED, BackgroundRun
from system_config import ROOT


def start_of(pid):
    """The process's start time (clock ticks since boot) read here, apart from the code tested."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            fields = handle.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] == "Z" else int(fields[19])


def tree_of(root):
    parents = {}
    for entry in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{entry}/stat") as handle:
                parents[int(entry)] = int(handle.read().rsplit(")", 1)[1].split()[1])
        except OSError:
            pass
    found, todo = [], [root]
    while todo:
        parent = todo.pop()
        for pid, ppid in parents.items():
            if ppid == parent:
                found.append((pid, start_of(pid)))
                todo.append(pid)
    return found


def write_record(folder, processes, driver, host=None):
    (folder / RECORD).write_text(json.dumps({"format": FORMAT, "host": host or socket.gethostname(),
                                             "boot_id": boot_id(), "driver": driver, "processes": processes}))


def sleeper():
    return subprocess.Popen(["sleep", "300"])


def test_only_recorded_processes_of_a_dead_driver_are_stopped(tmp_path):
    ours, reused, other = sleeper(), sleeper(), sleeper()
    try:
        dead = subprocess.Popen(["true"])
        dead.wait()
        record = [{"pid": ours.pid, "start": start_of(ours.pid), "name": "sleep"},
                  # A pid now held by another process than the one recorded: another start time.
                  {"pid": reused.pid, "start": start_of(reused.pid) - 1, "name": "sleep"}]
        # While the recording driver lives, its processes are not leftovers.
        write_record(tmp_path, record, {"pid": os.getpid(), "start": start_of(os.getpid())})
        assert stop_leftovers(tmp_path) == [] and (tmp_path / RECORD).exists()
        # A record of another host names none of this host's processes.
        write_record(tmp_path, record, {"pid": dead.pid, "start": 0}, host="elsewhere")
        assert stop_leftovers(tmp_path) == [] and not (tmp_path / RECORD).exists()
        write_record(tmp_path, record, {"pid": dead.pid, "start": 0})
        stopped = stop_leftovers(tmp_path, grace_s=5)
        assert [p["pid"] for p in stopped] == [ours.pid]
        assert ours.wait(timeout=10) == -signal.SIGTERM
        assert reused.poll() is None and other.poll() is None
        assert not (tmp_path / RECORD).exists()
    finally:
        for process in (ours, reused, other):
            process.kill()
            process.wait()


def test_the_record_holds_what_started_below_the_driver_after_it_began_and_nothing_else(tmp_path):
    before = sleeper()                      # the caller's own child: not the run's
    existing = descendants(os.getpid())
    session = subprocess.Popen(["sh", "-c", "sleep 300 & wait"])        # a child with a child
    try:
        deadline = time.monotonic() + 10
        while not [p for p in tree_of(session.pid)] and time.monotonic() < deadline:
            time.sleep(0.05)
        record = ProcessRecord(tmp_path, existing)
        record.refresh()
        recorded = {p["pid"] for p in json.loads((tmp_path / RECORD).read_text())["processes"]}
        assert recorded == {session.pid} | {pid for pid, _ in tree_of(session.pid)}
        assert len(recorded) == 2 and before.pid not in recorded
        stopped = record.remove()
        assert {p["pid"] for p in stopped} == recorded and not (tmp_path / RECORD).exists()
        assert session.wait(timeout=10) is not None and before.poll() is None
    finally:
        for process in (before, session):
            process.kill()
            process.wait()


def test_a_resume_stops_what_a_killed_driver_left_running(tmp_path):
    run_dir = tmp_path / "run"
    bystander = sleeper()
    run = BackgroundRun(run_dir, *UNTIL_STOPPED)
    try:
        run.wait_for("explorer 0 finished trajectory 0")
        session = tree_of(run.process.pid)
        run.signal(signal.SIGKILL)
        run.process.wait(timeout=60)
        time.sleep(1.0)
        left = [(pid, start) for pid, start in session if start_of(pid) == start]
        assert left, "nothing outlived the driver: the case this test is about did not happen"
        resumed = subprocess.run([sys.executable, "launch.py", f"resume={run_dir}", "budget.trajectories=1"],
                                 cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert "took over the lock of pid" in resumed.stdout and "a dead earlier session" in resumed.stdout
        assert [pid for pid, start in left if start_of(pid) == start] == []
        assert bystander.poll() is None
    finally:
        run.end()
        bystander.kill()
        bystander.wait()
