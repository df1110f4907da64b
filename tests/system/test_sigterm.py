"""SIGTERM (what batch schedulers and container runtimes send) stops a training run like Ctrl-C:
explorers stop after their step, the learner writes its final checkpoint, summary.json says
"terminated", the exit status is 143; while it flies, a second launch on its folder is refused."""

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from macarons_launch.tasks import EXIT_BAD_CONFIG
from macarons_launch.signals import EXIT_TERMINATED
from learner.checkpoint import load_checkpoint

from background_run import UNTIL_STOPPED, BackgroundRun
from system_config import ROOT


def test_sigterm_is_a_clean_stop_and_a_second_launch_is_refused_meanwhile(tmp_path):
    run_dir = tmp_path / "run"
    # No periodic checkpoint after the first: only the final one can hold the updates.
    run = BackgroundRun(run_dir, *UNTIL_STOPPED, "learner.checkpoint_every=1000000")
    try:
        run.wait_for("explorer 0 finished trajectory 0")
        second = subprocess.run([sys.executable, "launch.py", f"resume={run_dir}", "budget.trajectories=5"],
                                cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert second.returncode == EXIT_BAD_CONFIG, second.stderr[-2000:]
        assert f"in use by pid {run.process.pid} on host {socket.gethostname()}" in second.stderr
        run.signal(signal.SIGTERM)
        status = run.process.wait(timeout=300)
    finally:
        run.end()
    assert status == EXIT_TERMINATED, run.output()
    assert "SIGTERM received" not in run.output()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["reason"] == "terminated" and "run finished (terminated)" in run.output()
    updates = summary["learner"]["updates"]
    assert sum(updates.values()) > 0
    assert load_checkpoint(run_dir / "checkpoints" / "latest.pt")["updates"] == updates
    rows = list(csv.DictReader(open(run_dir / "metrics" / "learner.csv")))
    assert len(rows) == sum(updates.values())
    # A clean end leaves no lock and no record of Ray processes behind.
    assert not (run_dir / "run.lock").exists() and not (run_dir / "ray_processes.json").exists()


# A launch (dispatch, as launch.py runs it) that sends itself SIGTERM at one moment of its start:
# once the run folder and its memory are locked (before the checks and Ray), inside ray.init once
# its node has started the GCS, raylet and agents (Ray's own handler would be in place there), or
# just after Ray has started.
EARLY = """
import os, signal, sys
sys.path[:0] = [{root!r}, {tests!r}]
import ray._private.node as node
import macarons_launch.ray_local as ray_local
import macarons_launch.training as training
from macarons_launch.tasks import dispatch
from system_config import compose_config

moment, line = sys.argv[1], sys.argv[2:]

def sigterm_then(real, after=False):
    def call(*args, **kwargs):
        if not after:
            os.kill(os.getpid(), signal.SIGTERM)
        out = real(*args, **kwargs)
        if after:
            os.kill(os.getpid(), signal.SIGTERM)
        return out
    return call

if moment == "locked":
    training._checks = sigterm_then(training._checks)
elif moment == "ray starting":
    node.Node.start_ray_processes = sigterm_then(node.Node.start_ray_processes, after=True)
else:
    ray_local.ray_log_file = sigterm_then(ray_local.ray_log_file)      # the first thing after the start
sys.exit(dispatch(compose_config(*line), overrides=line))
"""


def _group(pgid: int) -> list[str]:
    """The live processes of a process group (a launch started in a session of its own: every
    process Ray started for it stays in its group, orphaned or not)."""
    found = []
    for entry in os.listdir("/proc"):
        try:
            fields = open(f"/proc/{entry}/stat").read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if entry.isdigit() and int(fields[2]) == pgid and fields[0] != "Z":
            found.append(f"{entry} {open(f'/proc/{entry}/cmdline').read().replace(chr(0), ' ')[:60]}")
    return found


@pytest.mark.parametrize("moment", ["locked", "ray starting", "ray started"])
def test_sigterm_while_the_run_starts_stops_cleanly_and_leaves_nothing_running(tmp_path, moment):
    """A SIGTERM some 30 s into a launch, while Ray and the actors started, killed the driver at
    once (exit 143 by the signal, no message) and left run.lock, memory.zarr.lock and
    ray_processes.json behind (issue 26, item 5); inside ray.init, Ray's own handler stopped its
    GCS and raylet but left the raylet's agents running."""
    from system_config import make_run, snapshot

    run = make_run(tmp_path / "run")
    before = snapshot(run)
    script = EARLY.format(root=str(ROOT), tests=str(ROOT / "tests" / "system"))
    process = subprocess.Popen([sys.executable, "-c", script, moment, f"resume={run}", "budget.trajectories=2",
                                "learner.fresh_on_resume=true"], cwd=ROOT, text=True, start_new_session=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        out, err = process.communicate(timeout=300)
    finally:
        process.kill()
    assert process.returncode == EXIT_TERMINATED, out[-2000:] + err[-2000:]
    assert "stopped by SIGTERM while the run started: nothing was run" in err and "Traceback" not in err
    deadline = time.monotonic() + 20
    while _group(process.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _group(process.pid) == []                                     # no Ray process outlives it
    left = {name for name in ("run.lock", "memory.zarr.lock", "ray_processes.json") if (run / name).exists()}
    assert left == set()
    if moment == "locked":
        assert snapshot(run) == before                                   # nothing was written
