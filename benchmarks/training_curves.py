"""Learning curves of a training run from its own logs: the ground-truth diagnostics and AUC of
every training trajectory (metrics/trajectories.csv, logged, never trained on) and the replay
losses (metrics/learner.csv), against training minutes.

    python benchmarks/training_curves.py runs/pd-main --out docs/figures/training_curves.png
    python benchmarks/training_curves.py runs/pd-main --csv docs/figures/training_curves.csv

A trajectory's minute is when it ended, counted per explorer from the run's start (its flight
seconds summed); the bold lines are running means over `--window` trajectories. The scenes are
the training scenes (procedural), not the evaluation's.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

KEYS = ("auc", "occupancy_auroc", "occupancy_accuracy", "gain_spearman", "depth_abs_rel")


def trajectory_rows(run: Path) -> list[dict]:
    path = run / "metrics" / "trajectories.csv"
    if not path.is_file():
        sys.exit(f"{path}: no trajectories logged")
    rows = list(csv.DictReader(open(path, newline="")))
    ended: dict[str, float] = {}
    out = []
    for row in rows:
        explorer = row["explorer"]
        ended[explorer] = ended.get(explorer, 0.0) + float(row["seconds"])
        entry = {"explorer": int(explorer), "trajectory": int(row["trajectory"]), "scene": row["scene"],
                 "minutes": ended[explorer] / 60}
        for key in KEYS:
            value = row.get(key, "")
            entry[key] = float(value) if value not in ("", None) else None
        out.append(entry)
    return sorted(out, key=lambda e: e["minutes"])


def loss_rows(run: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    path = run / "metrics" / "learner.csv"
    rows = [r for r in csv.DictReader(open(path, newline="")) if r["loss"]]
    if not rows:
        return {}
    start = float(rows[0]["time"])
    out = {}
    for name in sorted({r["network"] for r in rows}):
        mine = [r for r in rows if r["network"] == name]
        out[name] = (np.array([(float(r["time"]) - start) / 60 for r in mine]),
                     np.array([float(r["loss"]) for r in mine]))
    return out


def running_mean(values: np.ndarray, window: int) -> np.ndarray:
    out = np.empty(len(values))
    for i in range(len(values)):
        chunk = values[max(0, i - window + 1):i + 1]
        out[i] = np.nanmean(chunk) if np.isfinite(chunk).any() else np.nan
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, default=None, help="PNG to write")
    parser.add_argument("--csv", type=Path, default=None, help="CSV of the per-trajectory values")
    parser.add_argument("--window", type=int, default=10)
    args = parser.parse_args(argv)
    print(f"command: python {' '.join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])}")
    rows = trajectory_rows(args.run)
    thirds = np.array_split(np.arange(len(rows)), 3)
    print(f"{len(rows)} trajectories over {rows[-1]['minutes']:.0f} minutes; means per third of the run:")
    print("| trajectories | minutes | " + " | ".join(KEYS) + " |")
    print("| --- | --- |" + " --- |" * len(KEYS))
    for part in thirds:
        if not len(part):
            continue
        cells = []
        for key in KEYS:
            values = [rows[i][key] for i in part if rows[i][key] is not None]
            cells.append(f"{np.mean(values):.3f}" if values else "-")
        print(f"| {part[0]}-{part[-1]} | {rows[part[0]]['minutes']:.0f}-{rows[part[-1]]['minutes']:.0f} | "
              + " | ".join(cells) + " |")
    if args.csv is not None:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["explorer", "trajectory", "scene", "minutes", *KEYS])
            writer.writeheader()
            writer.writerows(rows)
    if args.out is not None:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        losses = loss_rows(args.run)
        figure, axes = plt.subplots(1, 2, figsize=(12, 4.5), dpi=100)
        minutes = np.array([r["minutes"] for r in rows])
        for key, colour in zip(("auc", "occupancy_auroc", "occupancy_accuracy", "gain_spearman"),
                               ("C0", "C1", "C2", "C3")):
            values = np.array([np.nan if r[key] is None else r[key] for r in rows])
            if not np.isfinite(values).any():
                continue
            axes[0].plot(minutes, values, ".", color=colour, alpha=0.35)
            axes[0].plot(minutes, running_mean(values, args.window), color=colour, linewidth=2, label=key)
        axes[0].set_xlabel("training minutes")
        axes[0].set_ylabel("per training trajectory (ground truth)")
        axes[0].set_ylim(0, 1)
        axes[0].grid(alpha=0.3)
        axes[0].legend(loc="lower right")
        axes[0].set_title(f"{args.run.name}: training-scene diagnostics")
        for name, (t, loss) in losses.items():
            window = max(1, len(loss) // 50)
            axes[1].plot(t, running_mean(loss, window), label=f"{name} loss (running mean of {window})")
        axes[1].set_xlabel("training minutes")
        axes[1].set_ylabel("replay loss")
        axes[1].grid(alpha=0.3)
        axes[1].legend(loc="upper right")
        axes[1].set_title("replay losses")
        figure.tight_layout()
        args.out.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(args.out)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
