"""Depth of a weights file against the renderer, on seeded flights through scenes.

Each scene is flown along seeded random walks over its pose grid (walk w starts at start pose
w, every move goes to a random valid neighbour and captures `frames_per_step` frames, as the
explorer captures them). Every frame with m earlier frames in its walk gets the depth network's
prediction from the RGB frames and poses alone (workers.depth_source.NetworkDepth, exactly
what an explorer runs); the renderer's depth scores it on the pixels it hits within the
sensor range (ground included, sky excluded), with the learning diagnostics' own metrics
(evaluation/learning_metrics.py). abs rel = mean |pred - gt| / gt, delta1 = share
of pixels with max(pred / gt, gt / pred) < 1.25; per frame, then the mean over a scene's
frames, then the mean over scenes. Known poses give metric depth: no median scaling.

    python benchmarks/bench_depth.py --weights weights/macarons-cpu.pt --scenes monuments \\
        --json depth.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402


def flight_poses(scene, walk: int, moves: int, frames_per_step: int, rng: np.random.Generator) -> list:
    """world_T_cam of one seeded random walk: the start pose, then frames_per_step per move."""
    pose = int(scene.start_poses[walk % len(scene.start_poses)])
    poses = [scene.pose_grid.world_T_cam(pose)]
    for _ in range(moves):
        neighbours = scene.neighbours(pose)
        if len(neighbours) == 0:
            break
        following = int(rng.choice(neighbours))
        poses.extend(scene.fly(pose, following, frames_per_step))
        pose = following
    return poses


def score_scene(scene, depth_source, walks: int, moves: int, frames_per_step: int, sensor_range: float,
                seed: int) -> dict:
    from evaluation.learning_metrics import depth_abs_rel, depth_delta1, depth_valid
    from workers.depth_source import rgb_tensor
    from workers.reconstruction import normalised_pose

    scale = scene.box.diagonal
    m = depth_source.net.cfg.num_sources
    rng = np.random.default_rng([seed, walks, moves])
    per_frame = []
    for walk in range(walks):
        sources = []
        for world_T_cam in flight_poses(scene, walk, moves, frames_per_step, rng):
            frame = scene.render(world_T_cam)
            pose = normalised_pose(frame.world_T_cam, scale)
            if len(sources) >= m:
                predicted = depth_source.depth(frame, pose, sources[-m:], scene.K, scale)
                truth = np.where(frame.mask, frame.depth / scale, 0.0)
                valid = depth_valid(predicted, truth, frame.mask, sensor_range)
                if valid.any():
                    per_frame.append((depth_abs_rel(predicted, truth, valid), depth_delta1(predicted, truth, valid)))
            sources.append((rgb_tensor(frame.rgb), pose))
    values = np.array(per_frame) if per_frame else np.full((1, 2), np.nan)
    return {"abs_rel": float(values[:, 0].mean()), "delta1": float(values[:, 1].mean()),
            "frames": len(per_frame)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", required=True,
                        help="a weights file, a learner checkpoint, or 'fresh' (untrained, seed 0)")
    parser.add_argument("--preset", default="cpu")
    groups = sorted(p.stem for p in (ROOT / "conf/scene").glob("*.yaml"))
    parser.add_argument("--scenes", default="monuments", choices=groups, help="a scene group of conf/scene/")
    parser.add_argument("--files", nargs="*", default=[], help="mesh files for --scenes files")
    parser.add_argument("--procedural", nargs="*", default=[], metavar="FAMILY:SEED",
                        help="with --scenes procedural: these procedural scenes instead of the group's")
    parser.add_argument("--walks", type=int, default=2, help="walks per scene (from its start poses)")
    parser.add_argument("--moves", type=int, default=12, help="moves per walk")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", default=None, help="write the results here")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from models.config import ModelsConfig
    from scenes.config import ScenesConfig
    from scenes.scene import load_scenes
    from workers.depth_source import NetworkDepth
    from models.networks import Networks

    preset = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/preset/{args.preset}.yaml"), resolve=True)
    scene_section = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/scene/{args.scenes}.yaml"), resolve=True)
    if args.scenes == "files":
        if not args.files:
            parser.error("--scenes files needs --files PATH ...")
        scene_section["files"] = list(args.files)
    if args.procedural:
        if args.scenes != "procedural":
            parser.error("--procedural goes with --scenes procedural")
        entries = [entry.partition(":") for entry in args.procedural]
        if any(not seed.isdigit() for _, _, seed in entries):
            parser.error("--procedural takes FAMILY:SEED entries, e.g. castle:11")
        scene_section["procedural"] = [{"family": family, "seed": int(seed)} for family, _, seed in entries]
    models = ModelsConfig.from_dict(preset["models"])
    networks = (Networks.fresh(models, 0) if args.weights == "fresh"
                else Networks.load(args.weights, models, preset.get("preset_name")))
    depth_source = NetworkDepth(networks.depth.eval())
    frames_per_step = int(preset["explorer"]["frames_per_step"])
    sensor_range = float(preset["explorer"]["sensor_range"])
    began = time.perf_counter()
    results = {}
    for scene in load_scenes(ScenesConfig.from_dict(scene_section, preset["camera"])):
        results[scene.name] = score_scene(scene, depth_source, args.walks, args.moves, frames_per_step,
                                          sensor_range, args.seed)
        r = results[scene.name]
        print(f"{scene.name:40s} abs rel {r['abs_rel']:.3f}  delta1 {r['delta1']:.3f}  ({r['frames']} frames)",
              flush=True)
    mean = {key: float(np.nanmean([r[key] for r in results.values()])) for key in ("abs_rel", "delta1")}
    command = "python " + " ".join(shlex.quote(a) for a in [str(Path(sys.argv[0]))] + sys.argv[1:])
    print(f"{'mean over ' + str(len(results)) + ' scenes':40s} abs rel {mean['abs_rel']:.3f}  "
          f"delta1 {mean['delta1']:.3f}   ({time.perf_counter() - began:.0f} s)")
    print(f"command: {command}")
    if args.json:
        Path(args.json).write_text(json.dumps({"scenes": results, "mean": mean, "command": command,
                                               "weights": args.weights, "preset": args.preset}, indent=2))


if __name__ == "__main__":
    main()
