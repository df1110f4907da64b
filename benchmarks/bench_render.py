"""Milliseconds per rendered frame (RGB + depth + mask) on the shared monuments
and procedural scenes, at 456x256 (paper) and at the cpu preset size.

Run on one core (the target is a 456x256 textured frame in < 50 ms there):
    taskset -c 0 python benchmarks/bench_render.py [--frames 30] [--scenes NAME ...]
Each scene renders the same poses (its start poses, then seeded valid grid
poses) at both sizes in one run, so the ratio column compares like with like;
"nearest/bilinear" times the nearest-texel lookup against the default
bilinear one, frame by frame alternately, at 456x256.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from scenes.config import PROJECT_ROOT, CameraConfig, ScenesConfig
from scenes.scene import build_scene, scene_mesh_for

SIZES = {"paper 456x256": (256, 456), "cpu 160x90": (90, 160)}


def _poses(scene, count: int, seed: int = 0) -> np.ndarray:
    valid = np.flatnonzero(scene.pose_grid.valid)
    extra = np.random.default_rng(seed).choice(valid, size=max(0, count - len(scene.start_poses)), replace=False)
    return np.concatenate([scene.start_poses, extra])[:count]


def _time_frames(scene, poses) -> tuple[float, float, float, float]:
    """(median ms, min ms, mean hit fraction, median ms with nearest-texel lookup)
    over the poses, after one warm-up frame. Bilinear (the default) and
    nearest frames alternate pose by pose, so machine noise hits both alike."""
    scene.render_pose(int(poses[0]))
    times, nearest, hits = [], [], []
    for pose in poses:
        for bilinear, sink in ((True, times), (False, nearest)):
            scene.renderer.bilinear = bilinear
            start = time.perf_counter()
            frame = scene.render_pose(int(pose))
            sink.append(1000.0 * (time.perf_counter() - start))
        hits.append(frame.mask.mean())
    scene.renderer.bilinear = True
    return float(np.median(times)), float(np.min(times)), float(np.mean(hits)), float(np.median(nearest))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--scenes", nargs="*", default=None, help="scene names to keep (default: all)")
    args = parser.parse_args(argv)
    monuments = sorted((PROJECT_ROOT / "assets" / "monuments").glob("*.glb"))
    section = {"files": [str(p) for p in monuments],
               "procedural": [{"family": f, "seed": 0} for f in ("castle", "temple", "village")]}
    configs = ScenesConfig.from_dict(section, {"height": 90, "width": 160}).scenes
    if args.scenes:
        configs = [c for c in configs if c.name in args.scenes]
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"command: python {' '.join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])}  "
          f"(CPU cores available to this process: {affinity})")
    header = f"{'scene':34s} {'faces':>7s} {'parts':>5s} | " + " | ".join(
        f"{name:>13s} med/min ms" for name in SIZES) + " | ratio | nearest/bilinear | hit"
    print(header)
    print("-" * len(header))
    rows = []
    for config in configs:
        mesh = scene_mesh_for(config)
        results = []
        for height, width in SIZES.values():
            scene = build_scene(mesh, config, CameraConfig(height, width, 60.0, 10_000))
            poses = _poses(scene, args.frames)
            results.append(_time_frames(scene, poses))
        (paper_med, paper_min, hit, paper_nearest), (cpu_med, cpu_min, _, _) = results
        rows.append(paper_med)
        print(f"{config.name:34s} {scene.mesh.n_faces:7d} {len(scene.mesh.parts):5d} | "
              f"{paper_med:13.1f} / {paper_min:5.1f}   | {cpu_med:13.1f} / {cpu_min:5.1f}   | "
              f"{paper_med / cpu_med:5.1f} | {paper_nearest / paper_med:16.2f} | {hit:.2f}")
    print(f"median over scenes at 456x256: {np.median(rows):.1f} ms/frame (target < 50 ms on one core)")


if __name__ == "__main__":
    main()
