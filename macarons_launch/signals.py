"""SIGTERM stops a run the way Ctrl-C does.

Batch schedulers and container runtimes stop a job with SIGTERM, then SIGKILL after a grace
period. Without a handler of its own the driver dies at once (Ray's fault handler prints its
stack dump): no final checkpoint, no summary. Inside `sigterm_stops()` the first SIGTERM
raises Terminated (a KeyboardInterrupt) in the main thread, which the supervisor handles like
Ctrl-C (explorers stop after their step, the learner writes its final checkpoint, summary.json says
"terminated"); once the run is stopping (that way, or at its budget), SIGTERM is ignored so
that the stop can finish.

The launch installs it from its first second (training.train_task, before the run folder is
claimed and Ray started): a SIGTERM while the run starts unwinds it (the locks released, the
Ray it started shut down) and the launch exits 143 without running anything. During Ray's start
a SIGTERM is kept and handed to it once Ray has started (ray_local.sigterm_after_start: Ray's
own handler would leave the raylet's agents running). The supervisor's own
`sigterm_stops()` inside finds it installed and uses the same StopSignals, so that once the
run is stopping a SIGTERM stays ignored until the launch has written its summary.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

# What a process stopped by SIGTERM conventionally exits with (128 + 15): a scheduler sees that
# the job did not finish its budget (`resume=<run folder>` continues it).
EXIT_TERMINATED = 143


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: stop cleanly. A KeyboardInterrupt, because Ray's blocking calls (ray.wait,
    ray.get) let only that through: they turn any other exception a signal handler raises into a
    SystemError, and this one into a plain KeyboardInterrupt, so the reason is kept apart
    (StopSignals.terminated)."""


class StopSignals:
    """terminated: a SIGTERM arrived; stopping(): the run is stopping, later SIGTERMs are ignored
    so that the stop (final checkpoint) can finish."""

    def __init__(self):
        self.terminated = False
        self._stopping = False

    def stopping(self) -> None:
        self._stopping = True

    def handler(self, signum, frame) -> None:
        if self.terminated or self._stopping:
            return
        self.terminated = True
        raise Terminated()


@contextmanager
def sigterm_stops():
    """Within: the first SIGTERM raises Terminated in the main thread (only there can Python
    install a handler); yields the StopSignals; restores the previous handler after."""
    if threading.current_thread() is not threading.main_thread():
        yield StopSignals()
        return
    previous = signal.getsignal(signal.SIGTERM)
    if isinstance(getattr(previous, "__self__", None), StopSignals):
        yield previous.__self__       # installed further out: one stop for the whole launch
        return
    signals = StopSignals()
    # Installed after ray.init (a supervisor used alone) it replaces Ray's own handler in this process.
    signal.signal(signal.SIGTERM, signals.handler)
    try:
        yield signals
    finally:
        # A handler installed from C (Ray's) reads back as None: the default is what is left.
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
