"""Seconds per 100-step evaluation trajectory, per policy, with a preset's settings.

    python benchmarks/bench_evaluation.py [--preset cpu] [--scene monuments|procedural]
        [--index 0] [--starts 1] [--steps 100]

Builds one scene from the preset's config (Hydra compose, as launch.py does),
then flies every baseline from the same start(s) and prints a table:
seconds per trajectory, seconds per NBV step, the ratio to the random walk
(all measured in this one run) and the AUC reached.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from evaluation.baselines import make_policy  # noqa: E402
from evaluation.config import EvaluationConfig  # noqa: E402
from evaluation.runner import ground_truth_points, run_trajectory, trajectory_seed  # noqa: E402
from scenes.config import ScenesConfig  # noqa: E402
from scenes.scene import build_scene, scene_mesh_for  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--scene", default="monuments")
    parser.add_argument("--index", type=int, default=0, help="which scene of the group")
    parser.add_argument("--starts", type=int, default=1)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--policies", default="random,volumetric,oracle")
    args = parser.parse_args()

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        cfg = compose("config", overrides=[f"preset={args.preset}", f"scene={args.scene}",
                                           "task=evaluate", f"policy=[{args.policies}]",
                                           f"evaluation.steps={args.steps}",
                                           "evaluation.progress=false"])
    plain = OmegaConf.to_container(cfg, resolve=True)
    config = EvaluationConfig.from_dict(plain["evaluation"], policy=plain["policy"],
                                        seed=plain["seed"])
    scenes_config = ScenesConfig.from_cfg(plain)
    scene_config = scenes_config.scenes[args.index]
    began = time.perf_counter()
    scene = build_scene(scene_mesh_for(scene_config), scene_config, scenes_config.camera,
                        scene_config.name)
    build_seconds = time.perf_counter() - began
    began = time.perf_counter()
    points = ground_truth_points(scene, config, args.index)
    points_seconds = time.perf_counter() - began

    rows = []
    for name in config.policies:
        seconds, aucs = [], []
        for start_number in range(args.starts):
            seed = trajectory_seed(config.seed, args.index, start_number)
            trajectory = run_trajectory(scene, make_policy(name, config), points,
                                        int(scene.start_poses[start_number]), config, seed,
                                        start_number)
            seconds.append(trajectory.seconds)
            aucs.append(trajectory.auc)
        rows.append((name, float(np.mean(seconds)), float(np.mean(aucs))))

    print(f"command: python {' '.join(sys.argv)}")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores visible, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    print(f"scene {scene.name}: {scene.mesh.n_faces} faces, image {scene.height}x{scene.width}, "
          f"{scene.pose_grid.n_poses} grid poses; build {build_seconds:.1f} s; "
          f"{len(points)} ground-truth points in {points_seconds:.1f} s")
    print(f"{args.steps} NBV steps, {config.frames_per_step} frames per step, "
          f"{args.starts} start(s), variant {config.coverage.variant}")
    print("| policy | s / trajectory | s / step | x random | AUC |")
    print("| --- | --- | --- | --- | --- |")
    reference = next((row[1] for row in rows if row[0] == "random"), rows[0][1])
    for name, seconds, auc in rows:
        print(f"| {name} | {seconds:.2f} | {seconds / args.steps:.3f} | "
              f"{seconds / reference:.1f} | {auc:.3f} |")


if __name__ == "__main__":
    main()
