"""The watch loop of a training run: the lifecycle of one learner actor and `workers` explorer
actors, and their restarts.

Faults: an explorer whose process dies is restarted by Ray (max_restarts) and given its
remaining trajectories again; a learner that dies comes back from its last checkpoint and is
started again; Ctrl-C, SIGTERM (signals) or the minutes budget asks every explorer to stop after
its current step and the learner to write its final checkpoint. Pending calls are bounded with
ray.wait. What the run records is the recorder's (recorder.Recorder), what it shows the
display's (display.RunConsole).
"""

from __future__ import annotations

import time
import uuid

import ray
from ray.exceptions import ActorUnavailableError, GetTimeoutError, RayActorError

from macarons_launch.display import RunConsole
from macarons_launch.recorder import Recorder, remaining_trajectories
from macarons_launch.signals import sigterm_stops


class Supervisor:
    """processes: the run's processes.ProcessRecord when it started its own Ray (None: a Ray it
    joined), refreshed whenever a new actor process appears. Each finished trajectory goes to
    the recorder (once) and to the console."""

    def __init__(self, plan, task: str, processes=None):
        self.plan, self.task, self.processes = plan, task, processes
        self.progress: dict[int, dict] = {}
        self.status: dict = {}
        self.restarts = {"learner": 0, "explorers": {}}
        self._pids: dict[int, set] = {}
        self._finished_seen: dict[int, tuple[int | None, int]] = {}     # explorer -> (pid, summaries read)
        self.console = RunConsole(plan.progress, plan.memory_url, plan.explorer.explorer.steps, plan.budget.minutes)
        self.recorder = Recorder(plan.run_dir)

    # ---- the loop ---------------------------------------------------------------------------
    def run(self) -> dict:
        """Start the actors, watch them until the budget, Ctrl-C or SIGTERM, stop them cleanly
        (final checkpoint); returns the summary."""
        from learner.actor import remote_learner

        began = time.monotonic()
        with sigterm_stops() as signals:
            # The specs go by value (a few KB, inlined in each actor's creation task, which Ray
            # keeps to restart it). Put in the object store and passed as references, they made
            # Ray warn that a restart may fail once the reference is gone (ray-project/ray#53727).
            self._specs = (self.plan.learner, self.plan.explorer)
            # Unique per run: a sweep's jobs, or runs sharing a cluster, never find another's learner.
            self._learner_name = f"macarons-learner-{uuid.uuid4().hex[:12]}"
            learner = remote_learner(self._specs[0], self._learner_name, self.plan.learner_placement)
            explorers, runs = {}, {}
            try:
                self._start(learner, explorers, runs)
                reason = self._watch(learner, explorers, runs, began)
            except KeyboardInterrupt:         # Ctrl-C, or SIGTERM (signals.Terminated)
                reason = "terminated" if signals.terminated else "interrupted"
            signals.stopping()
            self._stop(explorers, runs)
            if reason == "budget":
                self._drain(learner)
            learner_summary = self._stop_learner(learner)
        self.recorder.close()
        memory = self.console.memory_now()       # fresh at the end
        return {"reason": reason, "seconds": time.monotonic() - began, "task": self.task, "memory": memory,
                "finished_trajectories": {str(k): v for k, v in sorted(self.recorder.finished.items())},
                "learner": learner_summary, "explorers": self.progress, "restarts": self.restarts,
                "trajectories": self.recorder.rows()}

    def _start(self, learner, explorers: dict, runs: dict) -> None:
        from workers.actor import remote_explorer

        plan = self.plan
        ray.get(learner.start.remote())
        # Process ids from the start, so that a process dying before the first poll still
        # counts as a restart (restarts are counted as process ids seen, see _poll).
        self._saw("learner", ray.get(learner.pid.remote()))
        remaining = remaining_trajectories(plan.budget.trajectories, plan.workers, self.recorder.finished_before)
        for i in range(plan.workers if self.task == "train" else 0):
            explorers[i] = remote_explorer(self._specs[1], i, self._learner_name, plan.explorer_placement)
        # Every explorer builds its first scene, then all start flying at once (a build beside
        # a flight would only slow that flight down).
        flying = [i for i in explorers if remaining[i] != 0]
        prepared = {explorers[i].prepare.remote(): i for i in flying}
        ready, _ = ray.wait(list(prepared), num_returns=len(prepared), timeout=600)
        for ref in ready:
            try:
                self._saw(prepared[ref], ray.get(ref)["pid"])
            except RayActorError:
                pass                   # died already: Ray restarts it, run() below waits for that
        for i in flying:
            runs[i] = explorers[i].run.remote(remaining[i])

    def _watch(self, learner, explorers: dict, runs: dict, began: float) -> str:
        """Poll until the run ends by itself; returns the reason."""
        plan = self.plan
        with self.console:
            while True:
                self._watch_runs(explorers, runs, plan.budget.trajectories)
                self._poll(learner, explorers)
                self.console.update(self.progress, self.status,
                                    remaining_trajectories(plan.budget.trajectories, plan.workers,
                                                           self.recorder.finished))
                if self.status.get("error"):
                    raise RuntimeError(f"the learner failed: {self.status['error']}")
                if self.task == "train" and not runs:
                    return "budget"
                if self.task == "replay" and self.status.get("caught_up"):
                    return "memory replayed"
                if plan.budget.minutes is not None and time.monotonic() - began > 60 * plan.budget.minutes:
                    return "minutes budget"

    def _saw(self, who, pid: int) -> None:
        """A process id of the learner or an explorer; a new one (a start or a restart) goes into
        the run's record of its Ray processes."""
        pids = self._pids.setdefault(who, set())
        if pid not in pids:
            pids.add(pid)
            if self.processes is not None:
                self.processes.refresh()

    def _watch_runs(self, explorers, runs, per_explorer) -> None:
        if not runs:
            time.sleep(self.plan.poll_s)
            return
        ready, _ = ray.wait(list(runs.values()), num_returns=len(runs), timeout=self.plan.poll_s)
        for i, ref in list(runs.items()):
            if ref not in ready:
                continue
            try:
                for summary in ray.get(ref):
                    self._record(summary)
                del runs[i]
            except RayActorError as error:
                # The process died (or is still restarting): Ray restarts the actor; it continues
                # with its next trajectory. Restarts are counted by process ids (see _poll).
                if isinstance(error, ActorUnavailableError):
                    time.sleep(0.5)
                remaining = remaining_trajectories(per_explorer, self.plan.workers, self.recorder.finished)[i]
                if remaining == 0:
                    del runs[i]
                else:
                    runs[i] = explorers[i].run.remote(remaining)

    def _poll(self, learner, explorers) -> None:
        refs = {explorers[i].progress.remote(): i for i in explorers}
        refs_finished = {explorers[i].finished.remote(self._finished_seen.get(i, (None, 0))[1]): i
                         for i in explorers}
        status_ref = learner.status.remote()
        everything = list(refs) + list(refs_finished) + [status_ref]
        ready, _ = ray.wait(everything, num_returns=len(everything), timeout=self.plan.poll_s)
        for ref in ready:
            try:
                value = ray.get(ref)
            except RayActorError:
                continue
            if ref in refs:
                i = refs[ref]
                self.progress[i] = value
                self._saw(i, value["pid"])
                self.restarts["explorers"][i] = len(self._pids[i]) - 1
            elif ref in refs_finished:
                i, (pid, summaries) = refs_finished[ref], value
                seen_pid, seen = self._finished_seen.get(i, (None, 0))
                if seen_pid is not None and pid != seen_pid:
                    self._finished_seen[i] = (pid, 0)      # a restarted process: ask it for all
                    continue
                for summary in summaries:
                    self._record(summary)
                self._finished_seen[i] = (pid, seen + len(summaries))
        if status_ref in ready:
            try:
                self.status = ray.get(status_ref)
            except RayActorError:
                self.status = {**self.status, "restarting": True}
                return
            self._saw("learner", self.status["pid"])
            self.restarts["learner"] = len(self._pids["learner"]) - 1
            if not self.status.get("started"):
                learner.start.remote()     # a restarted learner (restored from its checkpoint)

    def _record(self, summary: dict) -> None:
        if self.recorder.record(summary):
            self.console.trajectory_finished(summary)

    def _stop(self, explorers, runs) -> None:
        for actor in explorers.values():
            actor.stop.remote()
        deadline = time.monotonic() + 120
        while runs and time.monotonic() < deadline:
            ready, _ = ray.wait(list(runs.values()), num_returns=1, timeout=1.0)
            for i, ref in list(runs.items()):
                if ref in ready:
                    try:
                        for summary in ray.get(ref):
                            self._record(summary)
                    except RayActorError:
                        pass
                    del runs[i]
        closes = [actor.close.remote() for actor in explorers.values()]
        ray.wait(closes, num_returns=len(closes), timeout=30)
        self._poll_final(explorers)

    def _poll_final(self, explorers) -> None:
        refs = {explorers[i].progress.remote(): i for i in explorers}
        ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=10) if refs else ([], [])
        for ref in ready:
            try:
                self.progress[refs[ref]] = ray.get(ref)
            except RayActorError:
                pass

    def _drain(self, learner, timeout_s: float = 120.0) -> None:
        """Let the learner do the replay it owes for the last inserted steps (bounded)."""
        deadline, settled = time.monotonic() + timeout_s, 0
        while time.monotonic() < deadline and settled < 2:
            try:
                status = ray.get(learner.status.remote(), timeout=30)
            except (RayActorError, GetTimeoutError):
                time.sleep(1.0)
                continue
            if status.get("error"):
                return
            if not status.get("started"):
                learner.start.remote()
            settled = settled + 1 if status["lag"] == 0 else 0
            time.sleep(max(self.plan.learner.config.wait_s * 4, 0.2))

    def _stop_learner(self, learner) -> dict:
        for _ in range(3):
            try:
                return ray.get(learner.stop.remote(), timeout=300)
            except (RayActorError, GetTimeoutError):
                time.sleep(1.0)
        return dict(self.status)
