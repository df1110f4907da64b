"""Planner quality against training minutes: one `task=evaluate` per weights snapshot of a run.

    python benchmarks/auc_at_snapshots.py --snapshot 0=runs/depth-only.pt \
        --snapshot 20=runs/pd-main/snapshots/ckpt-20min.pt ... [--policy macarons_perfect_depth]
        [--control] [--scene monuments] [--starts 1] [--workers 2] [--out runs/auc-at-snapshots]

For each MINUTES=FILE (a weights file or a learner checkpoint, e.g. copies of a run's
checkpoints/latest.pt taken every 10 minutes) it runs `python launch.py task=evaluate` with
`evaluation.weights=FILE` and the policy, on the same scenes and starts, and reads back the AUC
(mean over scenes) and the learning diagnostics (occupancy AUROC and accuracy, Spearman of
predicted against true gains, ground truth). `--control` adds the policy's untrained control
(fresh seeded networks) as the row "untrained". Prints a table, writes <out>/curve.csv and
<out>/curve.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = ("auc", "occupancy_auroc", "occupancy_accuracy", "gain_spearman")


def evaluate(policy: str, weights: str | None, args, run_dir: Path) -> dict:
    # This benchmark's own folder: a run again measures again (an evaluation refuses a folder
    # that holds one).
    shutil.rmtree(run_dir, ignore_errors=True)
    command = [sys.executable, "launch.py", f"preset={args.preset}", "task=evaluate", f"scene={args.scene}",
               f"policy=[{policy}]", f"evaluation.n_starts={args.starts}", f"workers={args.workers}",
               f"run_dir={run_dir}"]
    if weights is not None:
        command.append(f"evaluation.weights={Path(weights).resolve()}")
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} failed (exit {done.returncode}):\n{done.stderr[-3000:]}")
    average = json.loads((run_dir / "results.json").read_text())["average"][policy]
    return {"auc": average["auc_mean_over_scenes"], **{k: average["diagnostics"].get(k) for k in COLUMNS[1:]}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--snapshot", action="append", required=True, metavar="MINUTES=FILE")
    parser.add_argument("--policy", default="macarons_perfect_depth")
    parser.add_argument("--control", action="store_true", help="add the untrained control as a row")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--scene", default="monuments")
    parser.add_argument("--starts", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="runs/auc-at-snapshots")
    args = parser.parse_args()
    snapshots = []
    for entry in args.snapshot:
        minutes, _, path = entry.partition("=")
        if not path or not Path(path).is_file():
            sys.exit(f"--snapshot {entry!r}: expected MINUTES=FILE with an existing file")
        snapshots.append((float(minutes), path))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    if args.control:
        began = time.perf_counter()
        rows.append({"minutes": "untrained", "file": "", **evaluate(f"{args.policy}_untrained", None, args,
                                                                     out / "untrained")})
        print(f"untrained: {rows[-1]} ({time.perf_counter() - began:.0f} s)", flush=True)
    for minutes, path in sorted(snapshots):
        began = time.perf_counter()
        rows.append({"minutes": minutes, "file": path, **evaluate(args.policy, path, args, out / f"min{minutes:g}")})
        print(f"{minutes:g} min: {rows[-1]} ({time.perf_counter() - began:.0f} s)", flush=True)
    with open(out / "curve.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=["minutes", "file", *COLUMNS])
        writer.writeheader()
        writer.writerows(rows)
    print(f"\n{args.policy} on scene={args.scene}, {args.starts} start(s) per scene, preset {args.preset}")
    print("| training minutes | AUC | occupancy AUROC | occupancy accuracy | gain Spearman |")
    print("| --- | --- | --- | --- | --- |")
    for row in rows:
        minutes = row["minutes"] if isinstance(row["minutes"], str) else f"{row['minutes']:g}"
        print(f"| {minutes} | " + " | ".join(f"{row[k]:.3f}" if row[k] is not None else "-" for k in COLUMNS) + " |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trained = [r for r in rows if not isinstance(r["minutes"], str)]
    figure, axes = plt.subplots(1, len(COLUMNS), figsize=(4 * len(COLUMNS), 3.2))
    for axis, key in zip(axes, COLUMNS):
        axis.plot([r["minutes"] for r in trained], [r[key] for r in trained], "o-", label=args.policy)
        if args.control and rows[0][key] is not None:
            axis.axhline(rows[0][key], color="grey", linestyle="--", label="untrained control")
        axis.set_xlabel("training minutes")
        axis.set_title(key.replace("_", " "))
        axis.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(out / "curve.png", dpi=110)
    print(f"\nwritten {out / 'curve.csv'} and {out / 'curve.png'}")
    print("command: python benchmarks/auc_at_snapshots.py " + " ".join(sys.argv[1:]))


if __name__ == "__main__":
    main()
