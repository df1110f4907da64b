"""Depth updates per minute, the old path against the new, side by side in one run.

Every path is Learner.update("depth") (the optimiser step included) of a learner built from the
preset's learner and models sections with the same seed (hence the same fresh weights), in a
process of its own on one torch thread, all fed the same stream of batches and timed in turns
(old, new, old, new, ...):
- old: the Depth Hints swept again at every replay (learner.hint_cache_mb=0) and the loss's
  kernels as they were (models.loss_kernels.reference: torch's avg_pool2d, SSIM's target
  statistics per image pair, everything out of place; the same values bit for bit);
- new: the learner as configured: each stored window's hints swept once (learner/hint_cache.py),
  the box means as nine shifted sums, the target's statistics once, the sweep in place;
- with --old-commit REV, also the code of that commit (`git archive`, its own conf/), untouched,
  to check that the old path costs what the code before cost.

The stream: windows of a seeded flight through a procedural scene at the preset's camera (the
frames an explorer stores), each batch `--newest` newest windows plus `--batch` uniform draws
with replacement over a pool of windows, as memory_store's sampler draws them. The newest window
changes every `--replay` updates (one inserted step per `replay.depth` updates). The new path's
cache starts empty, so it sweeps a window the first time it is drawn: with `--replays R` (the
draws a window gets while it is in the memory) the pool holds draws / R windows and a draw misses
with probability about (1 - e^-R) / R. R = 2.5 is online training at the cpu preset (replay.depth
5, batch 2, memories of 5 trajectories); the recipe's depth stage (task=replay, batch 4, 2,400
stored windows) drew 2.7 per window at 1,614 updates and 6.7 at 4,000. --warm sweeps every window
of the stream before timing (a long run's steady state).

    python benchmarks/bench_depth_update.py --json docs/figures/depth_update.json
    python benchmarks/bench_depth_update.py --updates 12 --warm --old-commit HEAD~1 --profile 2
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def flight(preset: dict, family: str, seed: int, frames: int):
    """(rgb (N, H, W, 3) uint8, world_T_cam (N, 4, 4) normalised) of a seeded flight."""
    import numpy as np
    from omegaconf import OmegaConf

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_depth import flight_poses
    from scenes.config import ScenesConfig
    from scenes.scene import load_scenes
    from workers.reconstruction import normalised_pose

    section = OmegaConf.to_container(OmegaConf.load(ROOT / "conf/scene/procedural.yaml"), resolve=True)
    section["procedural"] = [{"family": family, "seed": seed}]
    scene = next(iter(load_scenes(ScenesConfig.from_dict(section, preset["camera"]))))
    frames_per_step = int(preset["explorer"]["frames_per_step"])
    poses = flight_poses(scene, 0, math.ceil(frames / frames_per_step), frames_per_step,
                         np.random.default_rng([seed, frames]))
    if len(poses) < frames:
        sys.exit(f"the flight through {scene.name} has {len(poses)} frames, fewer than the {frames} needed")
    rendered = [scene.render(pose) for pose in poses[:frames]]
    return (np.stack([r.rgb for r in rendered]),
            np.stack([normalised_pose(r.world_T_cam, scene.box.diagonal) for r in rendered]))


def stream_windows(updates: int, batch: int, newest: int, replay: int, replays: float, seed: int):
    """(windows per batch: the untimed first batch, then one per update; pool size). Window w
    targets frame w + sources; the pool is windows 0..W-1, the newest windows follow it."""
    import numpy as np

    pool = max(1, round(updates * batch / replays))
    rng = np.random.default_rng([seed, 3])
    batches = []
    for u in range(updates + 1):
        first_newest = pool + (u // replay) * newest
        batches.append(list(range(first_newest, first_newest + newest)) + rng.integers(0, pool, size=batch).tolist())
    return batches, pool


# ---- the worker: one path, in its own process ------------------------------------------------------------
def worker(root: str, mode: str, stream_file: str, seed: int) -> None:
    """Reads a line per update from stdin, answers `seconds hits misses`. mode: old, new or
    commit (root is that commit's tree: its learner as it was, nothing switched)."""
    sys.path.insert(0, root)
    import contextlib
    from dataclasses import replace

    import numpy as np
    import torch
    from omegaconf import OmegaConf

    from learner.config import LearnerConfig
    from learner.learner import Learner
    from learner.replay import ReplaySettings
    from memory_store.batch import Batch, BatchIds, frame_step
    from models.config import ModelsConfig
    from scenes.camera import intrinsics

    torch.set_num_threads(1)
    data = np.load(stream_file)
    preset = OmegaConf.to_container(OmegaConf.load(Path(root) / f"conf/preset/{str(data['preset'])}.yaml"),
                                    resolve=True)
    config = replace(LearnerConfig.from_dict(preset["learner"], {"depth": 1, "occupancy": 0, "coverage": 0}, "rgb"),
                     device="cpu")
    if mode == "old":
        config = replace(config, hint_cache_mb=0)
    models = ModelsConfig.from_dict(preset["models"])
    camera = preset["camera"]
    sources = models.depth.num_sources
    settings = ReplaySettings(height=camera["height"], width=camera["width"],
                              K=intrinsics(camera["height"], camera["width"], camera["fov_deg"]),
                              sources=sources, sensor_range=float(preset["explorer"]["sensor_range"]),
                              models=models, augmentation=config.augmentation)
    rgb, poses, windows = data["rgb"], data["poses"], data["windows"]
    span, frames_per_step = sources + 2, int(preset["explorer"]["frames_per_step"])
    batches = []
    for u, row in enumerate(windows):
        target, n = row + sources, len(row)
        ids = BatchIds(explorer_id=np.zeros(n, np.int64), trajectory=np.zeros(n, np.int64), slot=np.zeros(n, np.int64),
                       # The untimed first batch under another generation: the cache keeps none of it.
                       generation=np.full(n, 1 if u else 0, np.int64),
                       step=np.array([frame_step(int(f), frames_per_step) for f in target]), frame=target,
                       weights_version=np.zeros(n, np.int64), newest=np.arange(n) < int(data["newest"]))
        batches.append(Batch("depth", {"rgb": np.stack([rgb[w:w + span] for w in row]),
                                       "world_T_cam": np.stack([poses[w:w + span] for w in row])}, {}, ids))

    class StreamSampler:
        def __init__(self):
            self.next, self.store = 0, self

        def sample(self, kind, batch_size):
            self.next += 1
            return batches[(self.next - 1) % len(batches)]

    learner = Learner(config, settings, StreamSampler(), seed=seed)
    kernel = contextlib.nullcontext
    if mode == "old":
        from models.loss_kernels import reference as kernel
    cache = learner._hint_cache() if mode == "new" else None

    def update():
        with kernel():
            return learner.update("depth").seconds

    update()
    if mode == "new":
        if bool(data["warm"]):
            for b in batches[1:]:
                cache.hints(b)
        cache.hits = cache.misses = 0
    print("ready", flush=True)
    for line in sys.stdin:
        if line.startswith("profile"):
            from torch.profiler import ProfilerActivity, profile

            with profile(activities=[ProfilerActivity.CPU]) as prof:
                for _ in range(int(line.split()[1])):
                    update()
            print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=14), file=sys.stderr, flush=True)
            print("done", flush=True)
            continue
        seconds = update()
        print(seconds, *((cache.hits, cache.misses) if cache is not None else (0, 0)), flush=True)


def start(root: Path, mode: str, stream_file: str, seed: int) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    process = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker", mode, "--root", str(root),
                                "--stream", stream_file, "--seed", str(seed)], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True, env=env, cwd=str(root))
    if process.stdout.readline().strip() != "ready":
        sys.exit(f"the {mode} worker did not start")
    return process


def ask(process: subprocess.Popen, line: str) -> str:
    process.stdin.write(line + "\n")
    process.stdin.flush()
    return process.stdout.readline()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--scene", default="castle:0", help="FAMILY:SEED of the procedural scene flown")
    parser.add_argument("--updates", type=int, default=30, help="timed updates per path")
    parser.add_argument("--batch", type=int, default=None, help="uniform draws per batch (default: the preset's)")
    parser.add_argument("--newest", type=int, default=1, help="newest windows per batch (one per explorer)")
    parser.add_argument("--replay", type=int, default=5, help="updates per inserted step (replay.depth)")
    parser.add_argument("--replays", type=float, default=2.5, help="draws per window while it is stored")
    parser.add_argument("--warm", action="store_true", help="every window's hints cached before timing")
    parser.add_argument("--old-commit", default=None, metavar="REV",
                        help="also time the code of this commit (git archive into a temporary folder)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", type=int, default=0, metavar="N",
                        help="then profile N more updates of each path (torch.profiler, printed on stderr)")
    parser.add_argument("--json", default=None, help="write the results here")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--root", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--stream", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.root, args.worker, args.stream, args.seed)
        return
    sys.path.insert(0, str(ROOT))
    import numpy as np
    from omegaconf import OmegaConf

    family, _, scene_seed = args.scene.partition(":")
    if not scene_seed.isdigit():
        parser.error("--scene takes FAMILY:SEED, e.g. castle:0")
    preset = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/preset/{args.preset}.yaml"), resolve=True)
    batch = args.batch or int(preset["learner"]["batch"]["depth"])
    sources = int(preset["models"]["depth"]["num_sources"])
    began = time.perf_counter()
    windows, pool = stream_windows(args.updates, batch, args.newest, args.replay, args.replays, args.seed)
    rgb, poses = flight(preset, family, int(scene_seed), max(max(w) for w in windows) + sources + 2)
    with tempfile.TemporaryDirectory() as folder:
        stream_file = str(Path(folder) / "stream.npz")
        np.savez(stream_file, rgb=rgb, poses=poses, windows=np.array(windows), preset=args.preset,
                 newest=args.newest, warm=args.warm)
        roots = {"old": ROOT, "new": ROOT}
        if args.old_commit:
            tree = Path(folder) / "commit"
            tree.mkdir()
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.old_commit], capture_output=True)
            if archive.returncode:
                sys.exit(f"git archive {args.old_commit}: {archive.stderr.decode().strip()}")
            subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
            roots["commit"] = tree
        workers = {mode: start(root, mode, stream_file, args.seed) for mode, root in roots.items()}
        print(f"{args.preset} preset, {rgb.shape[2]} x {rgb.shape[1]}, batch {batch} + {args.newest} newest, one "
              f"thread per path, {args.updates} updates per path after one untimed; pool of {pool} windows "
              f"({'warm cache' if args.warm else f'{args.replays:g} draws per window, cold cache'}); "
              f"set-up {time.perf_counter() - began:.0f} s", flush=True)
        seconds = {mode: [] for mode in workers}
        counts = (0, 0)
        for u in range(args.updates):
            for mode, process in workers.items():
                answer = ask(process, "update").split()
                seconds[mode].append(float(answer[0]))
                if mode == "new":
                    counts = (int(answer[1]), int(answer[2]))
            print(f"  update {u + 1:3d}: " + "  ".join(f"{m} {s[-1]:6.2f} s" for m, s in seconds.items()), flush=True)
        if args.profile:
            for mode, process in workers.items():
                print(f"\n{mode}: {args.profile} updates, operators by self CPU time", file=sys.stderr, flush=True)
                ask(process, f"profile {args.profile}")
        for process in workers.values():
            process.stdin.close()
            process.wait()
    per_minute = {mode: 60 / statistics.mean(s) for mode, s in seconds.items()}
    hits, misses = counts
    command = "python " + " ".join(shlex.quote(a) for a in [str(Path(sys.argv[0]))] + sys.argv[1:])
    results = {"old_per_minute": per_minute["old"], "new_per_minute": per_minute["new"],
               "ratio": per_minute["new"] / per_minute["old"], "command": command, "preset": args.preset,
               "threads": 1, "updates": args.updates, "batch": batch, "newest": args.newest,
               "replays_per_window": None if args.warm else args.replays, "pool_windows": pool,
               "cache_hits": hits, "cache_misses": misses, "seconds": seconds}
    for mode, s in seconds.items():
        ratios = [o / n for o, n in zip(s, seconds["new"])]
        print(f"{mode:6s} {per_minute[mode]:5.1f} updates/min (mean {statistics.mean(s):.2f} s, median "
              f"{statistics.median(s):.2f} s)" + ("" if mode == "new" else
                                                   f"; new / {mode}: {per_minute['new'] / per_minute[mode]:.2f} "
                                                   f"(per-pair ratios: median {statistics.median(ratios):.2f}, "
                                                   f"range {min(ratios):.2f}-{max(ratios):.2f})"))
    if "commit" in seconds:
        results.update(commit=args.old_commit, commit_per_minute=per_minute["commit"],
                       ratio_to_commit=per_minute["new"] / per_minute["commit"])
    print(f"new path's hint cache over the timed updates: {hits} hits, {misses} misses "
          f"({misses / max(hits + misses, 1):.0%} of draws swept)")
    print(f"command: {command}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
