"""What a training run records in its folder, and reads back when it is resumed: a row per
finished trajectory in metrics/trajectories.csv, its coverage curve and learning diagnostics in
metrics/coverage/, its scalars in TensorBoard (tensorboard/explorers), the count of finished
trajectories per explorer in run_state.json (the budget of a resumed run), and summary.json at
the end. Recorder writes them as the supervisor hands it each finished trajectory."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from evaluation.learning_diagnostics import DIAGNOSTIC_KEYS
from macarons_config.errors import ConfigError
from macarons_config.safe_files import atomic_writer, make_folder, open_file, read_text, write_atomic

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
            state = json.loads(read_text(path))
            if state.get("format") != RUN_STATE_FORMAT:
                raise ValueError(f"format {state.get('format')!r}, expected {RUN_STATE_FORMAT!r}")
            return {int(k): int(v) for k, v in state["finished_trajectories"].items()}
        except (ValueError, KeyError, TypeError, AttributeError) as error:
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
    with open_file(path, "r", newline="") as handle:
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
    with open_file(path, "r", newline="") as handle:
        header = next(csv.reader(handle), None)
        rows = list(csv.DictReader(handle, fieldnames=header)) if header else []
    if header is None or tuple(header) == TRAJECTORY_FIELDS:
        return
    if not set(header) <= set(TRAJECTORY_FIELDS):
        raise ConfigError("resume", f"{path} has columns {sorted(set(header) - set(TRAJECTORY_FIELDS))} "
                                    f"this version does not write")
    with atomic_writer(path, newline="") as handle:
        writer = csv.DictWriter(handle, TRAJECTORY_FIELDS)
        writer.writeheader()
        writer.writerows(rows)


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
    write_atomic(Path(run_dir) / RUN_STATE, json.dumps({
        "format": RUN_STATE_FORMAT, "finished_trajectories": {str(k): v for k, v in sorted(finished.items())}}))


def remaining_trajectories(budget_per_explorer: int | None, workers: int, finished: dict[int, int]) -> dict:
    """Explorer -> trajectories still to fly under the budget (None: no trajectories budget)."""
    return {i: None if budget_per_explorer is None else max(0, budget_per_explorer - finished.get(i, 0))
            for i in range(workers)}


class Recorder:
    """The run's records of its finished trajectories: opened when the run starts (an older
    trajectories.csv upgraded, the counts of the run's earlier sessions read), record() for each
    finished trajectory, close() at the end.

    finished_before: trajectories each explorer finished in the run's earlier sessions;
    finished: the same, this session's included; trajectories: (explorer, trajectory) -> the row
    of each trajectory finished in this session."""

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)
        self.trajectories: dict[tuple[int, int], dict] = {}
        self.finished_before = finished_trajectories(self.run_dir)
        self.finished = dict(self.finished_before)
        metrics = self.run_dir / "metrics"
        make_folder(metrics)
        make_folder(metrics / "coverage")
        self._csv_path = metrics / "trajectories.csv"
        upgrade_trajectory_csv(self._csv_path)
        fresh = not self._csv_path.exists()
        self._csv_file = open_file(self._csv_path, "a", newline="")
        self._csv = csv.writer(self._csv_file)
        if fresh:
            self._csv.writerow(TRAJECTORY_FIELDS)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self._board = SummaryWriter(str(make_folder(self.run_dir / "tensorboard" / "explorers")))
        except ImportError:
            self._board = None

    def record(self, summary: dict) -> bool:
        """One finished trajectory (an explorer's summary of it): its CSV row, the run state, its
        coverage file, its TensorBoard scalars. False (and nothing written) for a trajectory
        already recorded (an explorer's summary can arrive twice: from its run call and from a
        poll of what it finished)."""
        key = (summary["explorer"], summary["trajectory"])
        if key in self.trajectories:
            return False
        coverage = summary.get("coverage")
        row = {k: summary.get(k) for k in TRAJECTORY_FIELDS}
        row["final_coverage"] = coverage[-1] if coverage else None
        timing = {k: summary[k] for k in ("cpu_s", "thread_cpu_s", "began_at", "ended_at") if k in summary}
        self.trajectories[key] = {**row, "weights_versions": summary["weights_versions"], **timing}
        self._csv.writerow([json.dumps(row[k]) if isinstance(row[k], list) else row[k] for k in TRAJECTORY_FIELDS])
        self._csv_file.flush()
        self.finished[key[0]] = self.finished.get(key[0], 0) + 1
        write_run_state(self.run_dir, self.finished)
        if coverage or summary.get("diagnostics"):
            name = f"explorer{summary['explorer']:03d}_trajectory{summary['trajectory']:05d}.json"
            write_atomic(self.run_dir / "metrics" / "coverage" / name, json.dumps(summary))
        if self._board is not None:
            scalars = {"auc": summary.get("auc"), **{key: summary.get(key) for key in DIAGNOSTIC_KEYS}}
            for tag, value in scalars.items():
                if value is not None:
                    self._board.add_scalar(f"{tag}/explorer{summary['explorer']}", value, summary["trajectory"])
        return True

    def rows(self) -> list[dict]:
        """This session's finished trajectories, in (explorer, trajectory) order."""
        return [self.trajectories[k] for k in sorted(self.trajectories)]

    def close(self) -> None:
        self._csv_file.close()
        if self._board is not None:
            self._board.close()


def refused_record(learner: dict | None, limit: float, memory_url: str) -> dict | None:
    """summary.json's `memory_refused`: what the learner refused as damaged (refusals, accepted
    reads, the share refused, the distinct items and the first of them named with why), against
    learner.max_refused_share (`exceeded`), with a one-line `message` for the console; None when
    the learner said nothing (a run that started none)."""
    refused = (learner or {}).get("memory_refused")
    if not refused:
        return None
    refusals, accepted = int(refused.get("refusals", 0)), int(refused.get("accepted", 0))
    share = refusals / (refusals + accepted) if refusals + accepted else 0.0
    record = {"refusals": refusals, "accepted": accepted, "share": share, "limit": limit,
              "exceeded": share > limit, "items": int(refused.get("items", 0)),
              "named": list(refused.get("named") or [])}
    updates = sum((learner.get("updates") or {}).values())
    first = f"; the first: {record['named'][0]}" if record["named"] else ""
    record["message"] = (f"the learner refused {refusals} of {refusals + accepted} item reads as damaged "
                         f"({100 * share:.1f} %, over learner.max_refused_share={limit}): {record['items']} "
                         f"distinct item(s){first}. It did {updates} update(s) in all, lag "
                         f"{float(learner.get('lag') or 0):.1f} inserts. Check the memory with python -m "
                         f"memory_store.check {memory_url}") if record["exceeded"] else None
    return record


def write_summary(summary: dict, plan, inserted_before: int, inserted: int) -> dict:
    """The run's summary completed (complete_summary) and written to <run_dir>/summary.json;
    returns it."""
    summary = complete_summary(summary, plan, inserted_before, inserted)
    write_atomic(plan.run_dir / "summary.json", json.dumps(summary, indent=2))
    return summary


def complete_summary(summary: dict, plan, inserted_before: int, inserted: int) -> dict:
    """The run's summary completed: track, steps inserted before and after, threads, the
    objective (mean ground-truth AUC of the last trajectory of each explorer), the mean learning
    diagnostics; returns it."""
    summary["track"] = plan.track
    summary["inserted_steps_before"] = inserted_before
    summary["explorer_threads"] = plan.explorer.threads
    summary["inserted_steps"] = inserted
    aucs = [t["auc"] for t in summary["trajectories"] if t.get("auc") is not None]
    summary["objective"] = float(sum(aucs[-plan.workers:]) / len(aucs[-plan.workers:])) if aucs else None
    summary["diagnostics"] = last_diagnostics(summary["trajectories"])
    return summary
