"""Depth quality against training time: scores a training run's checkpoints as they appear.

Every --every minutes (wall clock since the run's first checkpoint), the run's latest learner
checkpoint is scored on seeded flights through the evaluation scenes with
benchmarks/bench_depth.py's protocol (smaller: --walks, --moves), and one row is appended to
<run>/metrics/depth_curve.csv: minutes, depth updates, abs rel, delta1. It runs beside the
training (one thread) and stops when the run writes summary.json; `--plot` draws the CSV
into a PNG.

    python benchmarks/depth_curve.py runs/depth-pretrain --every 10
    python benchmarks/depth_curve.py runs/depth-pretrain --plot docs/figures/depth_curve.png
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

FIELDS = ("minutes", "depth_updates", "abs_rel", "delta1")


def plot(csv_path: Path, png: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(open(csv_path)))
    minutes = [float(r["minutes"]) for r in rows]
    figure, left = plt.subplots(figsize=(6, 3.6))
    left.plot(minutes, [float(r["abs_rel"]) for r in rows], "o-", color="tab:red", label="abs rel")
    left.set_xlabel("training minutes (2-core CPU)")
    left.set_ylabel("abs rel (lower is better)", color="tab:red")
    right = left.twinx()
    right.plot(minutes, [float(r["delta1"]) for r in rows], "s-", color="tab:blue", label="δ<1.25")
    right.set_ylabel("δ<1.25 (higher is better)", color="tab:blue")
    left.set_title(title, fontsize=9)
    figure.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(png, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--every", type=float, default=10.0, help="minutes between two scores")
    parser.add_argument("--scenes", default="monuments")
    parser.add_argument("--walks", type=int, default=1)
    parser.add_argument("--moves", type=int, default=6)
    parser.add_argument("--plot", default=None, help="draw <run>/metrics/depth_curve.csv into this PNG and exit")
    args = parser.parse_args()
    run = Path(args.run_dir)
    out = run / "metrics" / "depth_curve.csv"
    if args.plot:
        plot(out, Path(args.plot), f"depth on unseen {args.scenes}: {run.name}")
        return
    torch.set_num_threads(1)

    from bench_depth import score_scene
    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from scenes.scene import load_scenes
    from workers.depth_source import NetworkDepth
    from models.networks import Networks

    config = OmegaConf.to_container(OmegaConf.load(run / "config.yaml"), resolve=True)
    models = ModelsConfig.from_dict(config["models"])
    scene_section = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/scene/{args.scenes}.yaml"), resolve=True)
    scenes = load_scenes(ScenesConfig.from_dict(scene_section, config["camera"]))
    checkpoint = run / "checkpoints" / "latest.pt"
    while not checkpoint.is_file():
        time.sleep(5)
    began = checkpoint.stat().st_mtime
    fresh = not out.exists()
    with open(out, "a", newline="") as handle:
        writer = csv.writer(handle)
        if fresh:
            writer.writerow(FIELDS)
        while True:
            finished = (run / "summary.json").is_file()
            minutes = (time.time() - began) / 60
            state = torch.load(checkpoint, map_location="cpu", weights_only=True)
            networks = Networks.load(checkpoint, models)
            source = NetworkDepth(networks.depth.eval())
            results = [score_scene(s, source, args.walks, args.moves, config["explorer"]["frames_per_step"],
                                   config["explorer"]["sensor_range"], 0) for s in scenes]
            abs_rel = sum(r["abs_rel"] for r in results) / len(results)
            delta1 = sum(r["delta1"] for r in results) / len(results)
            writer.writerow([f"{minutes:.1f}", state["updates"]["depth"], f"{abs_rel:.4f}", f"{delta1:.4f}"])
            handle.flush()
            print(f"{minutes:6.1f} min  depth updates {state['updates']['depth']:5d}  abs rel {abs_rel:.3f}  "
                  f"delta1 {delta1:.3f}", flush=True)
            if finished:
                return
            deadline = time.time() + 60 * args.every
            while time.time() < deadline and not (run / "summary.json").is_file():
                time.sleep(10)


if __name__ == "__main__":
    main()
