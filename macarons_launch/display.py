"""The console of a training run. The live display (rich, on a terminal): a row per explorer
with the learning diagnostics of its trajectory in flight, the learner's line, and what the
memory holds (MemorySize re-reads it at a bounded rate). When stdout is not a terminal (a log
file, CI, nohup, a batch scheduler), Heartbeat prints one plain line at most every 30 s instead.
Beside them, the run's own lines: its track, each finished trajectory, the final summary.
RunConsole is what the supervisor calls."""

from __future__ import annotations

import shlex
import sys
import time

from evaluation.learning_diagnostics import DIAGNOSTIC_KEYS

# The live display's short names of the diagnostics.
DIAGNOSTIC_COLUMNS = ("abs rel", "d<1.25", "occ AUROC", "occ acc", "gain rho", "map P", "map R", "map F", "chamfer")


def clock_text(seconds: float | None) -> str:
    """h:mm:ss or m:ss; '-' when unknown."""
    if seconds is None:
        return "-"
    minutes, secs = divmod(int(max(seconds, 0.0)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours:d}:{minutes:02d}:{secs:02d}" if hours else f"{minutes:d}:{secs:02d}"


def explorer_eta_s(p: dict, remaining: int | None, steps_per_trajectory: int) -> float | None:
    """Seconds until an explorer has flown its `remaining` trajectories (the one in flight
    included) at its measured steps per second; None when unbounded or not measured yet."""
    rate = p.get("steps_per_s") or 0.0
    if remaining is None or rate <= 0:
        return None
    if remaining == 0:
        return 0.0
    in_flight = max(steps_per_trajectory - int(p.get("step") or 0), 0)
    return ((remaining - 1) * steps_per_trajectory + in_flight) / rate


def run_eta_s(progress: dict, remaining: dict | None, steps_per_trajectory: int, elapsed_s: float,
              budget_minutes: float | None) -> float | None:
    """Seconds until the run stops by itself: the last explorer's trajectory budget or the
    minutes budget, whichever comes first; None when neither bounds it (or no rate yet)."""
    etas = []
    if remaining and progress:
        per_explorer = [explorer_eta_s(progress[i], remaining.get(i), steps_per_trajectory) for i in progress]
        if all(eta is not None for eta in per_explorer):
            etas.append(max(per_explorer))
    if budget_minutes is not None:
        etas.append(max(60.0 * budget_minutes - elapsed_s, 0.0))
    return min(etas) if etas else None


class MemorySize:
    """What the memory holds, for the live display: committed steps and kept trajectories (the
    commit tables, one small read per explorer) re-read at most every counts_every_s; stored
    bytes (a walk over the store's files) at most every bytes_every_s."""

    def __init__(self, url: str, counts_every_s: float = 2.0, bytes_every_s: float = 30.0):
        self.url, self.counts_every_s, self.bytes_every_s = url, counts_every_s, bytes_every_s
        self._store = None
        self._value = {"committed_steps": 0, "trajectories": 0, "inserted_steps": 0, "bytes": 0}
        self._counts_at = self._bytes_at = -float("inf")

    def get(self, now: float | None = None) -> dict:
        from memory_store import MemoryStore

        now = time.monotonic() if now is None else now
        counts_due, bytes_due = now - self._counts_at >= self.counts_every_s, now - self._bytes_at >= self.bytes_every_s
        if (counts_due or bytes_due) and self._store is None:
            self._store = MemoryStore.open(self.url, read_only=True)
        if counts_due:
            stats = self._store.stats(with_bytes=False).values()
            self._value.update(committed_steps=sum(s.committed_steps for s in stats),
                               trajectories=sum(s.trajectories for s in stats),
                               inserted_steps=sum(s.inserted_steps for s in stats))
            self._counts_at = now
        if bytes_due:
            self._value["bytes"] = self._store.stored_bytes()
            self._bytes_at = now
        return dict(self._value)


def learner_caption(status: dict, memory: dict | None) -> str:
    """The learner's line of the live display: updates per network, last losses, samples per
    insert, weights version, lag, and what the memory holds."""
    updates = status.get("updates") or {}
    inserts = status.get("inserts") or 0
    per_insert = {k: f"{v / inserts:.2f}" for k, v in updates.items()} if inserts else {}
    losses = {k: (f"{v:.4f}" if v is not None else "-") for k, v in (status.get("last_loss") or {}).items()}
    line = (f"learner: updates {updates} losses {losses} samples/insert {per_insert} version {status.get('version')} "
            f"inserts {inserts} lag {status.get('lag', 0):.1f} updates/s {status.get('updates_per_s', 0):.2f}")
    if memory is not None:
        line += (f"\nmemory: {memory['committed_steps']} steps in {memory['trajectories']} kept trajectories "
                 f"({memory['inserted_steps']} ever inserted), {memory['bytes'] / 2**20:.1f} MiB")
    return line


class Display:
    """A live rich table per explorer and for the learner (only on a terminal)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.live = None

    def __enter__(self):
        if self.enabled:
            from rich.live import Live

            self.live = Live(refresh_per_second=2)
            self.live.__enter__()
        return self

    def __exit__(self, *exc):
        if self.live is not None:
            self.live.__exit__(*exc)

    def update(self, progress: dict, status: dict, memory: dict | None = None, pace: "Pace | None" = None) -> None:
        if self.live is None:
            return
        table = explorer_table(progress, pace)
        caption = learner_caption(status, memory)
        if pace is not None:
            caption = f"elapsed {clock_text(pace.elapsed_s)}, ETA {clock_text(pace.eta_s)}\n{caption}"
        table.caption = caption
        self.live.update(table)


class Pace:
    """Where a run stands against its budget, for the display: steps per trajectory,
    trajectories still owed per explorer (None: unbounded), elapsed seconds and the run's ETA."""

    def __init__(self, progress: dict, steps_per_trajectory: int, remaining: dict | None, elapsed_s: float,
                 budget_minutes: float | None):
        self.steps_per_trajectory, self.remaining, self.elapsed_s = steps_per_trajectory, remaining, elapsed_s
        self.eta_s = run_eta_s(progress, remaining, steps_per_trajectory, elapsed_s, budget_minutes)

    def explorer_eta_s(self, explorer: int, p: dict) -> float | None:
        owed = None if self.remaining is None else self.remaining.get(explorer)
        return explorer_eta_s(p, owed, self.steps_per_trajectory)


def explorer_table(progress: dict, pace: Pace | None = None):
    """The display's rich Table: a row per explorer (explorer -> its progress() dict), with its
    step of the trajectory's steps and its ETA when the pace is known, and the learning
    diagnostics of its trajectory in flight so far (ground truth, never trained on)."""
    from rich.table import Table

    table = Table(title="MACARONS training")
    for column in ("explorer", "scene", "trajectory", "step", "steps/s", "ETA", "weights", "waited s", "done",
                   *DIAGNOSTIC_COLUMNS):
        table.add_column(column)
    for i in sorted(progress):
        p = progress[i]
        diagnostics = p.get("diagnostics") or {}
        step = str(p.get("step")) if pace is None else f"{p.get('step')}/{pace.steps_per_trajectory}"
        eta = "-" if pace is None else clock_text(pace.explorer_eta_s(i, p))
        table.add_row(str(i), str(p.get("scene")), str(p.get("trajectory")), step,
                      f"{p.get('steps_per_s', 0):.2f}", eta, str(p.get("version")), f"{p.get('wait_s', 0):.0f}",
                      str(p.get("finished")),
                      *("-" if diagnostics.get(key) is None else f"{diagnostics[key]:.3f}" for key in DIAGNOSTIC_KEYS))
    return table


def heartbeat_line(progress: dict, status: dict, memory: dict | None, elapsed_s: float,
                   steps_per_trajectory: int | None = None, eta_s: float | None = None) -> str:
    """One plain line: elapsed time and the run's ETA, each explorer's scene, trajectory and
    step (of steps_per_trajectory), the learner's updates and weights version, what the memory
    holds."""
    of = f"/{steps_per_trajectory}" if steps_per_trajectory else ""
    explorers = "; ".join(f"{i}: {p.get('scene')} trajectory {p.get('trajectory')} step {p.get('step')}{of}"
                          for i, p in sorted(progress.items())) or "starting"
    updates = status.get("updates") or {}
    line = (f"[{clock_text(elapsed_s)} elapsed, ETA {clock_text(eta_s)}] explorers {explorers} | learner updates "
            f"{', '.join(f'{k} {v}' for k, v in updates.items()) or '-'}, weights version {status.get('version')}")
    if memory is not None:
        line += (f" | memory {memory['committed_steps']} steps in {memory['trajectories']} trajectories, "
                 f"{memory['bytes'] / 2**20:.1f} MiB")
    return line


class Heartbeat:
    """The display of a run whose stdout is not a terminal: heartbeat_line at most every
    every_s seconds (the first at the first update), flushed, so that `python launch.py > log`
    shows the run moving long before its first trajectory ends."""

    def __init__(self, enabled: bool, every_s: float = 30.0, stream=None, clock=time.monotonic):
        self.enabled, self.every_s, self.clock = enabled, float(every_s), clock
        self.stream = sys.stdout if stream is None else stream
        self.began = clock()
        self.last = -float("inf")

    def due(self) -> bool:
        return self.enabled and self.clock() - self.last >= self.every_s

    def update(self, progress: dict, status: dict, memory: dict | None = None, pace: Pace | None = None) -> None:
        if not self.due():
            return
        now = self.clock()
        self.last = now
        steps, eta = (None, None) if pace is None else (pace.steps_per_trajectory, pace.eta_s)
        print(heartbeat_line(progress, status, memory, now - self.began, steps, eta), file=self.stream, flush=True)


class RunConsole:
    """What the supervisor shows while it watches a run: within `with`, the live display when
    the run shows progress on a terminal (train.progress), else the heartbeat (both made on
    entering, so the heartbeat counts time from the watch's start); a line per finished
    trajectory; what the memory holds (MemorySize of the run's memory)."""

    def __init__(self, progress: bool, memory_url: str, steps_per_trajectory: int | None = None,
                 budget_minutes: float | None = None, clock=time.monotonic):
        self.progress = progress
        self.memory_size = MemorySize(memory_url)
        self.display: Display | None = None
        self.heartbeat: Heartbeat | None = None
        self.steps_per_trajectory, self.budget_minutes, self.clock = steps_per_trajectory, budget_minutes, clock
        self.began = clock()

    def __enter__(self):
        self.began = self.clock()
        self.display = Display(self.progress and sys.stdout.isatty())
        self.heartbeat = Heartbeat(not self.display.enabled)
        self.display.__enter__()
        return self

    def __exit__(self, *exc):
        self.display.__exit__(*exc)

    def update(self, progress: dict, status: dict, remaining: dict | None = None) -> None:
        """The explorers' progress and the learner's status, as last polled; remaining: the
        trajectories each explorer still owes (None: no trajectory budget)."""
        pace = None
        if self.steps_per_trajectory:
            pace = Pace(progress, self.steps_per_trajectory, remaining, self.clock() - self.began,
                        self.budget_minutes)
        self.display.update(progress, status, self.memory_size.get() if self.display.enabled else None, pace)
        if self.heartbeat.due():
            self.heartbeat.update(progress, status, self.memory_size.get(), pace)

    def memory_now(self) -> dict:
        """What the memory holds, read now (not at the display's bounded rate)."""
        return self.memory_size.get(now=float("inf"))

    @staticmethod
    def trajectory_finished(summary: dict) -> None:
        print(trajectory_line(summary), flush=True)


def trajectory_line(summary: dict) -> str:
    """The console line of a finished trajectory (an explorer's summary of it)."""
    return (f"explorer {summary['explorer']} finished trajectory {summary['trajectory']} on {summary['scene']}: "
            f"{summary['steps']} steps, {summary['steps_per_s']:.2f} steps/s, weights {summary['weights_versions']}"
            + (f", AUC {summary['auc']:.3f}" if "auc" in summary else ""))


def track_line(plan, plain: dict) -> str:
    """The console line that names the run's track (and what the perfect-depth track changes)."""
    if plan.track == "rgb":
        return "track rgb: explorers perceive depth with the depth network (RGB only)"
    asked = (plain.get("replay") or {}).get("depth")
    return (f"track perfect_depth (ablation, the paper's MACARONS-NBV setting): explorers perceive the "
            f"renderer's depth; the depth network is not trained (replay.depth {asked} -> 0), occupancy "
            f"and coverage learn from perfect depth")


def _pairs(mapping: dict | None, between: str = " ", value=str) -> str:
    """'a 1, b 2' of a mapping (None values as '-'), for the summary's lines."""
    return ", ".join(f"{k}{between}{'-' if v is None else value(v)}" for k, v in (mapping or {}).items())


def summary_lines(summary: dict, plan) -> str:
    """The console's account of a finished run (recorder.write_summary's summary)."""
    learner = summary.get("learner") or {}
    lines = [f"run finished ({summary['reason']}) in {clock_text(summary['seconds'])}, track {plan.track}",
             f"  trajectories finished per explorer, all sessions of the run: "
             f"{_pairs(summary.get('finished_trajectories'), ': ') or '-'}",
             f"  steps committed: {summary['inserted_steps']} (this run: "
             f"{summary['inserted_steps'] - summary['inserted_steps_before']})",
             f"  updates: {_pairs(learner.get('updates')) or '-'}; weights version {learner.get('version')}",
             f"  last losses: {_pairs(learner.get('last_loss'), value=lambda v: f'{v:.4g}') or '-'}"]
    aucs = [t["auc"] for t in summary["trajectories"] if t.get("auc") is not None]
    if aucs:
        lines.append("  AUC of the last training trajectories (ground truth): "
                     + ", ".join(f"{a:.3f}" for a in aucs[-plan.workers:]))
    diagnostics = summary.get("diagnostics")
    if diagnostics:
        lines.append("  learning diagnostics of each explorer's last trajectory (ground truth, mean): "
                     + ", ".join(f"{key} {'-' if value is None else f'{value:.3f}'}"
                                 for key, value in diagnostics.items()))
    memory = summary.get("memory")
    if memory:
        lines.append(f"  memory: {memory['committed_steps']} steps in {memory['trajectories']} kept trajectories, "
                     f"{memory['bytes'] / 2**20:.1f} MiB")
    lines.append(f"  written to {plan.run_dir} (memory {plan.memory_url}, checkpoints/, metrics/, "
                 f"tensorboard/, summary.json)")
    if summary["reason"] in ("interrupted", "terminated"):
        lines.append(f"  continue it with: python launch.py resume={shlex.quote(str(plan.run_dir))}")
    return "\n".join(lines)
