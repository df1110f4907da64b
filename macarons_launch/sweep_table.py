"""The table of a sweep (`python launch.py -m ...`): once every job has run, Hydra calls
SweepTable.on_multirun_end, which writes results.md and results.csv into the sweep folder, one
row per job: its folder, its overrides, the objective (the mean ground-truth AUC of its
explorers' last trajectories, what an Optuna sweep maximises), why it stopped and its minutes.
Each job's folder is named by its number and its overrides (conf/config.yaml, hydra.sweep)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import yaml
from hydra.experimental.callback import Callback

COLUMNS = ("job", "overrides", "objective", "reason", "minutes")


def sweep_rows(sweep_dir: Path) -> list[dict]:
    """A row per job folder of the sweep holding a summary.json, in job order; a job that left
    none (it failed, or is refused) has its reason 'no summary'."""
    rows = []
    for folder in sorted((p for p in sweep_dir.iterdir() if p.is_dir() and p.name.split("_", 1)[0].isdigit()),
                         key=lambda p: int(p.name.split("_", 1)[0])):
        overrides_file = folder / "overrides.yaml"
        overrides = yaml.safe_load(overrides_file.read_text()) if overrides_file.is_file() else []
        row = {"job": folder.name, "overrides": " ".join(str(o) for o in overrides or []), "objective": None,
               "reason": "no summary", "minutes": None}
        summary_file = folder / "summary.json"
        if summary_file.is_file():
            summary = json.loads(summary_file.read_text())
            row.update(objective=summary.get("objective"), reason=summary.get("reason"),
                       minutes=None if summary.get("seconds") is None else round(summary["seconds"] / 60.0, 2))
        rows.append(row)
    return rows


def write_sweep_table(sweep_dir: Path) -> list[dict]:
    """results.csv and results.md of the sweep in sweep_dir; returns the rows."""
    rows = sweep_rows(sweep_dir)
    with open(sweep_dir / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    ranked = sorted(rows, key=lambda r: -r["objective"] if r["objective"] is not None else float("inf"))
    lines = ["| job | overrides | objective (AUC) | stopped | minutes |", "| --- | --- | --- | --- | --- |"]
    for row in ranked:
        objective = "-" if row["objective"] is None else f"{row['objective']:.3f}"
        minutes = "-" if row["minutes"] is None else f"{row['minutes']:.1f}"
        lines.append(f"| {row['job']} | `{row['overrides']}` | {objective} | {row['reason']} | {minutes} |")
    (sweep_dir / "results.md").write_text(
        f"# Sweep {sweep_dir.name}\n\nBest first; objective: the mean ground-truth AUC of each job's explorers' "
        f"last trajectories (logged, never trained on).\n\n" + "\n".join(lines) + "\n")
    return rows


class SweepTable(Callback):
    def on_multirun_end(self, config, **kwargs) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        if sweep_dir.is_dir():
            rows = write_sweep_table(sweep_dir)
            print(f"sweep table of {len(rows)} jobs: {sweep_dir / 'results.md'}, {sweep_dir / 'results.csv'}")
