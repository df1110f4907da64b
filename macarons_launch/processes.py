"""The Ray processes a run started on this host, recorded in its folder, so that the next launch
of that run folder can stop what a dead session left running.

A driver killed with SIGKILL leaves Ray's agents (DashboardAgent, RuntimeEnvAgent) orphaned and
listening for a minute or more, and possibly workers. A run that started its own local Ray
records, in `<run>/ray_processes.json`, every process below the driver (the Ray session: GCS,
raylet, agents, monitors, the actors' workers) by pid *and* start time (/proc/<pid>/stat, in
clock ticks since boot) with the host and boot id. The next launch of the same folder, once it
holds the run lock (so the recording driver has ended), stops each recorded process that still
runs with the same start time: a pid reused by another process has another start time and is
left alone, and nothing that was not recorded is ever signalled. A run joined to a cluster
(`ray.address`) or to a Ray its caller started records nothing: those processes are not the
run's.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import time
from pathlib import Path

from macarons_config.safe_files import UnsafeFileError, read_text, write_atomic

RECORD = "ray_processes.json"
FORMAT = "macarons-ray-processes/1"


def process_start(pid: int) -> int | None:
    """Start time of a live process (clock ticks since boot), None if it does not exist."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            fields = handle.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    # Field 3 (state) is fields[0]; a zombie has exited and cannot be stopped again.
    return None if fields[0] == "Z" else int(fields[19])


def boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def descendants(root: int) -> list[dict]:
    """Every live process below `root` (children, their children, ...): pid, start, parent, name."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as handle:
                parent = int(handle.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(parent, []).append(int(entry))
    found, todo = [], [root]
    while todo:
        parent = todo.pop()
        for pid in children.get(parent, []):
            start = process_start(pid)
            if start is not None:
                found.append({"pid": pid, "start": start, "parent": parent, "name": _name(pid)})
                todo.append(pid)
    return found


def _name(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return ""
    return raw.replace(b"\0", b" ").strip().decode(errors="replace")[:120]


class ProcessRecord:
    """The run's record of its Ray processes: refresh() rewrites it (atomically) when the set
    changed; remove() ends it after a clean shutdown.

    The session is what ray.init started below this driver: the children that were not there
    before it (`existing`: descendants(os.getpid()) taken just before ray.init; whatever else
    the caller runs is not the run's), and everything below them (agents, workers)."""

    def __init__(self, run_dir: str | Path, existing: list[dict] = ()):
        self.path = Path(run_dir) / RECORD
        self.driver = {"pid": os.getpid(), "start": process_start(os.getpid())}
        self._not_ours = {(p["pid"], p["start"]) for p in existing}
        self._roots: list[dict] | None = None
        self._written: set[tuple[int, int]] = set()
        self._processes: dict[tuple[int, int], dict] = {}

    def refresh(self) -> None:
        below = descendants(os.getpid())
        if self._roots is None:
            self._roots = [p for p in below if p["parent"] == os.getpid()
                           and (p["pid"], p["start"]) not in self._not_ours]
        roots = {(p["pid"], p["start"]) for p in self._roots}
        session: set[int] = set()
        # descendants() lists a parent before its children: one pass finds the whole session.
        # Processes that ended stay in the record: harmless (their start time will not match),
        # and a worker restarted by Ray is added beside the one it replaced.
        for process in below:
            if (process["pid"], process["start"]) in roots or process["parent"] in session:
                session.add(process["pid"])
                self._processes[(process["pid"], process["start"])] = process
        if set(self._processes) == self._written:
            return
        record = {"format": FORMAT, "host": socket.gethostname(), "boot_id": boot_id(), "driver": self.driver,
                  "processes": list(self._processes.values())}
        write_atomic(self.path, json.dumps(record, indent=1))
        self._written = set(self._processes)

    def remove(self) -> list[dict]:
        """After ray.shutdown: stop any recorded process still running (this driver's own), then
        delete the record. Returns the processes it had to stop."""
        self.refresh()
        stopped = stop_recorded(list(self._processes.values()))
        self.path.unlink(missing_ok=True)
        return stopped


def stop_leftovers(run_dir: str | Path, grace_s: float = 5.0) -> list[dict]:
    """Stop the processes a dead earlier session of this run folder recorded and left running;
    returns them. Only for the launch that holds the run lock. Nothing is stopped when the record
    is of another host or boot, or when its driver still runs."""
    path = Path(run_dir) / RECORD
    try:
        # Never through a link: a record planted elsewhere would choose which processes to stop.
        record = json.loads(read_text(path))
    except (OSError, ValueError, UnsafeFileError):
        return []
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        return []
    if record.get("host") != socket.gethostname() or record.get("boot_id") != boot_id():
        path.unlink(missing_ok=True)        # another host's pids mean nothing here; after a reboot all ended
        return []
    driver = record.get("driver") or {}
    if driver.get("pid") is not None and process_start(driver["pid"]) == driver.get("start"):
        return []                             # that session is alive: its processes are not leftovers
    stopped = stop_recorded(record.get("processes") or [], grace_s)
    path.unlink(missing_ok=True)
    return stopped


def stop_recorded(processes: list[dict], grace_s: float = 5.0) -> list[dict]:
    """SIGTERM each listed process that still runs with its recorded start time, then SIGKILL
    what is left after grace_s; never this process or its parent."""
    protected = {os.getpid(), os.getppid()}
    alive = [p for p in processes if p.get("pid") not in protected and _is(p)]
    for process in alive:
        _signal(process, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline and any(_is(p) for p in alive):
        time.sleep(0.1)
    for process in alive:
        if _is(process):
            _signal(process, signal.SIGKILL)
    return alive


def _is(process: dict) -> bool:
    return process_start(int(process["pid"])) == process.get("start")


def _signal(process: dict, signum: int) -> None:
    """Signal the recorded process and no other: through a pidfd, which keeps naming that
    process even if its pid is reused after the start-time check."""
    pid = int(process["pid"])
    try:
        handle = os.pidfd_open(pid)
    except ProcessLookupError:
        return
    except OSError:           # no pidfd on this kernel: the start-time check alone
        if _is(process):
            try:
                os.kill(pid, signum)
            except (ProcessLookupError, PermissionError):
                pass
        return
    try:
        if _is(process):
            signal.pidfd_send_signal(handle, signum)
    except (ProcessLookupError, PermissionError):
        pass
    finally:
        os.close(handle)
