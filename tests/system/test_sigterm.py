"""SIGTERM (what batch schedulers and container runtimes send) stops a training run like Ctrl-C:
explorers stop after their step, the learner writes its final checkpoint, summary.json says
"terminated", the exit status is 143; while it flies, a second launch on its folder is refused."""

import csv
import json
import signal
import socket
import subprocess
import sys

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
