"""NBV steps per second of the whole distributed system (launch.py task=train), by number of
explorers, with and without learning, side by side in one run.

Each configuration is one `python launch.py` run (its own local Ray) with one trajectory of
--steps steps per explorer, read back from its summary.json:
- steps/s: all explorers' steps / the longest trajectory's wall time (explorers run at once);
- wait s: time explorers spent waiting on the learner's rate limiter (summed);
- updates/s: the learner's updates per second over its life in that run.
The cube initialisation is skipped (learner.initialisation.iterations=0) so runs compare the
steady state. Example:

    python benchmarks/bench_system.py --preset cpu --workers 1 2 4 --steps 8 --learning-steps 4
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_once(preset: str, workers: int, steps: int, replay: str, folder: Path, timeout: float) -> dict:
    command = [sys.executable, "launch.py", f"preset={preset}", f"workers={workers}", f"explorer.steps={steps}",
               f"replay={replay}", "budget.trajectories=1", "budget.minutes=null", "train.progress=false",
               "train.log_coverage=false", "learner.initialisation.iterations=0", f"run_dir={folder}"]
    began = time.monotonic()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    if done.returncode:
        raise RuntimeError(f"{shlex.join(command)} failed:\n{done.stderr[-2000:]}")
    summary = json.loads((folder / "summary.json").read_text())
    trajectories = summary["trajectories"]
    steps_done = sum(t["steps"] for t in trajectories)
    longest = max(t["seconds"] for t in trajectories)
    learner = summary["learner"] or {}
    return {"workers": workers, "replay": replay, "steps": steps_done, "seconds": longest,
            "steps_per_s": steps_done / longest, "wait_s": sum(t["wait_s"] for t in trajectories),
            "updates": sum((learner.get("updates") or {}).values()),
            "updates_per_s": learner.get("updates_per_s") or 0.0, "wall_s": time.monotonic() - began}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--steps", type=int, default=8, help="steps per explorer, frozen weights")
    parser.add_argument("--learning-steps", type=int, default=4, help="steps per explorer, learning")
    parser.add_argument("--learning", default="paper", help="replay group of the learning runs")
    parser.add_argument("--no-learning", action="store_true", help="frozen runs only")
    parser.add_argument("--timeout", type=float, default=1800)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        modes = [("frozen", args.steps)] + ([] if args.no_learning else [(args.learning, args.learning_steps)])
        for replay, steps in modes:
            for workers in args.workers:
                row = run_once(args.preset, workers, steps, replay, Path(scratch) / f"{replay}_{workers}", args.timeout)
                rows.append(row)
                print(f"  done: {row}", file=sys.stderr, flush=True)
    print(f"command: {shlex.join([sys.executable, *sys.argv])}")
    print(f"preset {args.preset}; machine shared with other processes: compare ratios within this table")
    print(f"{'replay':>8} {'workers':>7} {'steps':>6} {'steps/s':>8} {'x w=1':>6} {'wait s':>7} "
          f"{'updates':>7} {'updates/s':>9} {'wall s':>7}")
    for row in rows:
        base = next(r for r in rows if r["replay"] == row["replay"] and r["workers"] == min(args.workers))
        print(f"{row['replay']:>8} {row['workers']:>7} {row['steps']:>6} {row['steps_per_s']:>8.3f} "
              f"{row['steps_per_s'] / base['steps_per_s']:>6.2f} {row['wait_s']:>7.1f} {row['updates']:>7} "
              f"{row['updates_per_s']:>9.3f} {row['wall_s']:>7.0f}")


if __name__ == "__main__":
    main()
