"""Speed-up of `task=evaluate` from workers=1 to workers=N, measured side by side in one run.

    python benchmarks/bench_evaluate_workers.py [--policy macarons] [--scenes 4] [--starts 2]
        [--workers 2] [--preset cpu] [--out runs/bench-evaluate-workers]

Runs `python launch.py task=evaluate` twice on the first `--scenes` shared monuments, with
workers=1 and then workers=N, and prints each run's wall time (the whole command, Ray's start
and every scene load included, as a user waits for it), the speed-up, and whether the two runs'
results.json and trajectory files are identical apart from timings. Needs a quiet machine:
another process on the cores is measured too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hydra import compose, initialize_config_dir  # noqa: E402

from evaluation.reports import without_timings  # noqa: E402


def same_outputs(one: Path, two: Path) -> tuple[bool, int]:
    """Whether two evaluation run folders hold the same results and trajectory files but for
    timings; and how many trajectory files were compared."""
    a, b = (json.loads((run / "results.json").read_text()) for run in (one, two))
    if without_timings(a["scenes"]) != without_timings(b["scenes"]):
        return False, 0
    names = sorted(p.name for p in (one / "trajectories").glob("*.json"))
    if names != sorted(p.name for p in (two / "trajectories").glob("*.json")):
        return False, 0
    for name in names:
        x, y = (json.loads((run / "trajectories" / name).read_text()) for run in (one, two))
        if without_timings(x) != without_timings(y):
            return False, len(names)
    return True, len(names)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="macarons")
    parser.add_argument("--scenes", type=int, default=4, help="the first N shared monuments")
    parser.add_argument("--starts", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--out", default="runs/bench-evaluate-workers")
    args = parser.parse_args()

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        files = list(compose("config", overrides=["scene=monuments"]).scene.files)[:args.scenes]
    out = Path(args.out).resolve()
    common = [f"preset={args.preset}", "task=evaluate", "scene=monuments", f"scene.files=[{','.join(files)}]",
              f"policy=[{args.policy}]", f"evaluation.n_starts={args.starts}",
              # A speed measurement: whatever file ships, perfect-depth stages or not.
              "evaluation.allow_perfect_depth_stages=true"]
    seconds = {}
    for workers in (1, args.workers):
        run_dir = out / f"workers{workers}"
        shutil.rmtree(run_dir, ignore_errors=True)       # this benchmark's own folder: measure afresh
        command = [sys.executable, "launch.py", *common, f"workers={workers}", f"run_dir={run_dir}"]
        began = time.perf_counter()
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
        seconds[workers] = time.perf_counter() - began
        if done.returncode != 0:
            sys.exit(f"workers={workers} failed (exit {done.returncode}):\n{done.stderr[-3000:]}")
        print(f"workers={workers}: {seconds[workers]:.1f} s wall", flush=True)
    identical, compared = same_outputs(out / "workers1", out / f"workers{args.workers}")
    speedup = seconds[1] / seconds[args.workers]
    print(f"\n{args.policy} on {len(files)} monuments x {args.starts} starts "
          f"({len(files) * args.starts} trajectories), preset {args.preset}, "
          f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}")
    print("| workers | wall seconds | speed-up |\n| --- | --- | --- |")
    print(f"| 1 | {seconds[1]:.1f} | 1.00 |")
    print(f"| {args.workers} | {seconds[args.workers]:.1f} | {speedup:.2f} |")
    print(f"results.json and {compared} trajectory files identical but for timings: {identical}")
    print("command: python benchmarks/bench_evaluate_workers.py " + " ".join(sys.argv[1:]))
    if not identical:
        sys.exit("the two runs' outputs differ")


if __name__ == "__main__":
    main()
