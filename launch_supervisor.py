"""The watch loop of a training run: one learner actor, `workers` explorer actors.

Faults: an explorer whose process dies is restarted by Ray (max_restarts) and given its
remaining trajectories again; a learner that dies comes back from its last checkpoint and is
started again; Ctrl-C, SIGTERM (launch_signals) or the minutes budget asks every explorer to
stop after its current step and the learner to write its final checkpoint. Pending calls are
bounded with ray.wait.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
import uuid
from pathlib import Path

import ray
from ray.exceptions import ActorUnavailableError, GetTimeoutError, RayActorError

from evaluation.learning_diagnostics import DIAGNOSTIC_KEYS
from launch_display import Display, Heartbeat, MemorySize
from launch_signals import sigterm_stops

# The learning diagnostics (ground truth, logged, never trained on) close each row.
TRAJECTORY_FIELDS = ("explorer", "trajectory", "scene", "start_pose", "steps", "seconds", "steps_per_s",
                     "wait_s", "weights_versions", "auc", "final_coverage") + DIAGNOSTIC_KEYS
RUN_STATE = "run_state.json"
RUN_STATE_FORMAT = "macarons-run-state/1"


def finished_trajectories(run_dir: Path) -> dict[int, int]:
    """Trajectories each explorer finished in this run folder, over all its sessions: from
    run_state.json (written atomically after every finished trajectory), else from the rows of
    metrics/trajectories.csv (runs made before the state file existed); {} for a new run."""
    path = Path(run_dir) / RUN_STATE
    if path.is_file():
        try:
            state = json.loads(path.read_text())
            if state.get("format") != RUN_STATE_FORMAT:
                raise ValueError(f"format {state.get('format')!r}, expected {RUN_STATE_FORMAT!r}")
            return {int(k): int(v) for k, v in state["finished_trajectories"].items()}
        except (ValueError, KeyError, TypeError, AttributeError) as error:
            from macarons_config.errors import ConfigError

            raise ConfigError("resume", f"{path} cannot be read ({error}); it counts the run's finished "
                                        f"trajectories for the budget") from error
    counts: dict[int, int] = {}
    for row in trajectory_rows(run_dir):
        counts[row["explorer"]] = counts.get(row["explorer"], 0) + 1
    return counts


def trajectory_rows(run_dir: Path) -> list[dict]:
    """Every finished trajectory of the run, as metrics/trajectories.csv lists them (explorer,
    trajectory as ints, auc and the diagnostics as floats or None); rows without an explorer
    number are skipped."""
    path = Path(run_dir) / "metrics" / "trajectories.csv"
    if not path.is_file():
        return []
    rows = []
    with open(path, newline="") as handle:
        for row in csv.DictReader(handle):
            if not (row.get("explorer") or "").isdigit():
                continue
            numbers = {key: float(row[key]) if row.get(key) not in (None, "") else None
                       for key in ("auc",) + DIAGNOSTIC_KEYS}
            rows.append({**row, "explorer": int(row["explorer"]), "trajectory": int(row["trajectory"]), **numbers})
    return rows


def upgrade_trajectory_csv(path: Path) -> None:
    """A metrics/trajectories.csv written before some of TRAJECTORY_FIELDS existed (a resumed
    older run) is rewritten with the full header, its rows' new columns empty (atomically)."""
    if not path.is_file():
        return
    with open(path, newline="") as handle:
        header = next(csv.reader(handle), None)
        rows = list(csv.DictReader(handle, fieldnames=header)) if header else []
    if header is None or tuple(header) == TRAJECTORY_FIELDS:
        return
    if not set(header) <= set(TRAJECTORY_FIELDS):
        from macarons_config.errors import ConfigError

        raise ConfigError("resume", f"{path} has columns {sorted(set(header) - set(TRAJECTORY_FIELDS))} "
                                    f"this version does not write")
    temporary = path.with_name(f".{path.name}.tmp")
    with open(temporary, "w", newline="") as handle:
        writer = csv.DictWriter(handle, TRAJECTORY_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(temporary, path)


def last_diagnostics(rows) -> dict | None:
    """DIAGNOSTIC_KEYS -> mean over the explorers' last diagnosed trajectories (None where
    none measured it); None when no trajectory was diagnosed."""
    last: dict = {}
    for row in rows:
        if any(row.get(key) is not None for key in DIAGNOSTIC_KEYS):
            if row["explorer"] not in last or row["trajectory"] > last[row["explorer"]]["trajectory"]:
                last[row["explorer"]] = row
    if not last:
        return None
    means = {}
    for key in DIAGNOSTIC_KEYS:
        values = [row[key] for row in last.values() if row.get(key) is not None]
        means[key] = sum(values) / len(values) if values else None
    return means


def write_run_state(run_dir: Path, finished: dict[int, int]) -> None:
    """Atomic: a reader (or a crash) sees the previous state or this one, never a mix."""
    path = Path(run_dir) / RUN_STATE
    temporary = path.with_name(f".{RUN_STATE}.tmp")
    temporary.write_text(json.dumps({"format": RUN_STATE_FORMAT,
                                     "finished_trajectories": {str(k): v for k, v in sorted(finished.items())}}))
    os.replace(temporary, path)


def remaining_trajectories(budget_per_explorer: int | None, workers: int, finished: dict[int, int]) -> dict:
    """Explorer -> trajectories still to fly under the budget (None: no trajectories budget)."""
    return {i: None if budget_per_explorer is None else max(0, budget_per_explorer - finished.get(i, 0))
            for i in range(workers)}


class Supervisor:
    """processes: the run's launch_processes.ProcessRecord when it started its own Ray (None:
    a Ray it joined), refreshed whenever a new actor process appears."""

    def __init__(self, plan, task: str, processes=None):
        self.plan, self.task, self.processes = plan, task, processes
        self.trajectories: dict[tuple[int, int], dict] = {}
        self.progress: dict[int, dict] = {}
        self.status: dict = {}
        self.restarts = {"learner": 0, "explorers": {}}
        self._pids: dict[int, set] = {}
        self._finished_seen: dict[int, tuple[int | None, int]] = {}     # explorer -> (pid, summaries read)
        # Finished trajectories per explorer over the run's earlier sessions, then this one.
        self.finished_before = finished_trajectories(plan.run_dir)
        self.finished = dict(self.finished_before)
        self.memory_size = MemorySize(plan.memory_url)
        metrics = plan.run_dir / "metrics"
        (metrics / "coverage").mkdir(parents=True, exist_ok=True)
        self._csv_path = metrics / "trajectories.csv"
        upgrade_trajectory_csv(self._csv_path)
        fresh = not self._csv_path.exists()
        self._csv_file = open(self._csv_path, "a", newline="")
        self._csv = csv.writer(self._csv_file)
        if fresh:
            self._csv.writerow(TRAJECTORY_FIELDS)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self._board = SummaryWriter(str(plan.run_dir / "tensorboard" / "explorers"))
        except ImportError:
            self._board = None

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
            learner = remote_learner(self._specs[0], self._learner_name)
            explorers, runs = {}, {}
            try:
                self._start(learner, explorers, runs)
                reason = self._watch(learner, explorers, runs, began)
            except KeyboardInterrupt:         # Ctrl-C, or SIGTERM (launch_signals.Terminated)
                reason = "terminated" if signals.terminated else "interrupted"
            signals.stopping()
            self._stop(explorers, runs)
            if reason == "budget":
                self._drain(learner)
            learner_summary = self._stop_learner(learner)
        self._csv_file.close()
        if self._board is not None:
            self._board.close()
        memory = self.memory_size.get(now=float("inf"))       # fresh at the end
        return {"reason": reason, "seconds": time.monotonic() - began, "task": self.task, "memory": memory,
                "finished_trajectories": {str(k): v for k, v in sorted(self.finished.items())},
                "learner": learner_summary, "explorers": self.progress, "restarts": self.restarts,
                "trajectories": [self.trajectories[k] for k in sorted(self.trajectories)]}

    def _start(self, learner, explorers: dict, runs: dict) -> None:
        from workers.actor import remote_explorer

        plan = self.plan
        ray.get(learner.start.remote())
        # Process ids from the start, so that a process dying before the first poll still
        # counts as a restart (restarts are counted as process ids seen, see _poll).
        self._saw("learner", ray.get(learner.pid.remote()))
        remaining = remaining_trajectories(plan.budget.trajectories, plan.workers, self.finished_before)
        for i in range(plan.workers if self.task == "train" else 0):
            explorers[i] = remote_explorer(self._specs[1], i, self._learner_name)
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
        display = Display(plan.progress and sys.stdout.isatty())
        heartbeat = Heartbeat(not display.enabled)
        with display:
            while True:
                self._watch_runs(explorers, runs, plan.budget.trajectories)
                self._poll(learner, explorers)
                display.update(self.progress, self.status, self.trajectories,
                               self.memory_size.get() if display.enabled else None)
                if heartbeat.due():
                    heartbeat.update(self.progress, self.status, self.memory_size.get())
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
                remaining = remaining_trajectories(per_explorer, self.plan.workers, self.finished)[i]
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
        key = (summary["explorer"], summary["trajectory"])
        if key in self.trajectories:
            return
        coverage = summary.get("coverage")
        row = {k: summary.get(k) for k in TRAJECTORY_FIELDS}
        row["final_coverage"] = coverage[-1] if coverage else None
        timing = {k: summary[k] for k in ("cpu_s", "thread_cpu_s", "began_at", "ended_at") if k in summary}
        self.trajectories[key] = {**row, "weights_versions": summary["weights_versions"], **timing}
        self._csv.writerow([json.dumps(row[k]) if isinstance(row[k], list) else row[k] for k in TRAJECTORY_FIELDS])
        self._csv_file.flush()
        self.finished[key[0]] = self.finished.get(key[0], 0) + 1
        write_run_state(self.plan.run_dir, self.finished)
        if coverage or summary.get("diagnostics"):
            name = f"explorer{summary['explorer']:03d}_trajectory{summary['trajectory']:05d}.json"
            (self.plan.run_dir / "metrics" / "coverage" / name).write_text(json.dumps(summary))
        if self._board is not None:
            scalars = {"auc": summary.get("auc"), **{key: summary.get(key) for key in DIAGNOSTIC_KEYS}}
            for tag, value in scalars.items():
                if value is not None:
                    self._board.add_scalar(f"{tag}/explorer{summary['explorer']}", value, summary["trajectory"])
        print(f"explorer {summary['explorer']} finished trajectory {summary['trajectory']} on {summary['scene']}: "
              f"{summary['steps']} steps, {summary['steps_per_s']:.2f} steps/s, weights {summary['weights_versions']}"
              + (f", AUC {summary['auc']:.3f}" if "auc" in summary else ""), flush=True)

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
