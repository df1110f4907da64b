"""`python launch.py ...` in a child process that the test signals (SIGTERM, SIGKILL), with its
output collected as it comes; whatever is left of its Ray session is stopped at the end."""

import os
import signal
import subprocess
import sys
import threading
import time

from system_config import ROOT

# A tiny run that flies until stopped: 2-step trajectories, one after the other.
UNTIL_STOPPED = ("preset=tiny", "workers=1", "explorer.steps=2", "budget=null", "replay=light",
                 "train.progress=false", "train.log_coverage=false", "ray.num_cpus=2")


class BackgroundRun:
    def __init__(self, run_dir, *args):
        self.run_dir = run_dir
        self.process = subprocess.Popen([sys.executable, "launch.py", *args, f"run_dir={run_dir}"], cwd=ROOT,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.out, self.err = [], []
        for stream, lines in ((self.process.stdout, self.out), (self.process.stderr, self.err)):
            threading.Thread(target=lambda s=stream, l=lines: l.extend(iter(s.readline, "")), daemon=True).start()

    def wait_for(self, text: str, timeout_s: float = 300) -> None:
        deadline = time.monotonic() + timeout_s
        while not any(text in line for line in list(self.out)):
            assert self.process.poll() is None, f"the run ended ({self.process.returncode}): {self.output()}"
            assert time.monotonic() < deadline, f"no {text!r} after {timeout_s} s: {self.output()}"
            time.sleep(0.2)

    def output(self) -> str:
        return "".join(self.out)[-3000:] + "\n--- stderr ---\n" + "".join(self.err)[-3000:]

    def signal(self, signum) -> None:
        os.kill(self.process.pid, signum)

    def end(self) -> None:
        """Kill the driver if it still runs, and stop what its session recorded (only that)."""
        from macarons_launch.processes import stop_leftovers

        if self.process.poll() is None:
            self.signal(signal.SIGKILL)
        self.process.wait(timeout=60)
        stop_leftovers(self.run_dir)
