"""How much a photometric loss can tell about depth on our renders (no network involved).

On seeded flights (benchmarks/bench_depth.py's walks) through the scenes, each target frame t
with sources t-1, t-2 (the network's) and t+1 (the loss's extra frame):
- the loss's per-pixel error (min over sources of 0.85 (1 - SSIM)/2 + 0.15 L1) when warping with
  the renderer's depth scaled by 0.5 .. 2, and with no warp at all (what auto-masking compares);
- winner-take-all depth of a plane sweep over that error (the Depth Hints proposal);
- a free depth map optimised by gradient descent on that loss alone from a constant start:
  whether the loss's gradient finds depth without a global search.
Each for plain renders and for RGB supersampled 2 x 2 (camera.supersample), side by side.
Metrics on pixels the renderer hits within the sensor range; this is a diagnostic that reads
ground truth, never a training signal.

    python benchmarks/bench_depth_signal.py --scenes monuments --walks 2 --moves 12 --every 25
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

SCALES = (0.5, 0.8, 1.0, 1.25, 2.0)


def windows(scene, walks, moves, frames_per_step, seed):
    """(rgb (F, 3, H, W), world_T_cam normalised (F, 4, 4), depth normalised (F, H, W), walk id (F,))."""
    from bench_depth import flight_poses

    scale = scene.box.diagonal
    rng = np.random.default_rng([seed, walks, moves])
    rgb, poses, depth, walk_id = [], [], [], []
    for walk in range(walks):
        for world_T_cam in flight_poses(scene, walk, moves, frames_per_step, rng):
            frame = scene.render(world_T_cam)
            rgb.append(frame.rgb)
            pose = world_T_cam.copy()
            pose[:3, 3] /= scale
            poses.append(pose)
            depth.append(np.where(frame.mask, frame.depth / scale, 0.0))
            walk_id.append(walk)
    return (torch.from_numpy(np.stack(rgb)).permute(0, 3, 1, 2).float() / 255,
            torch.from_numpy(np.stack(poses).astype(np.float32)),
            torch.from_numpy(np.stack(depth).astype(np.float32)), np.array(walk_id))


def measure(rgb, poses, depth, walk_id, K, every, sensor_range, optimise_steps):
    from models.cost_volume import depth_to_position, plane_depths, position_to_depth
    from models.depth_hints import plane_sweep_hint
    from models.depth_loss import depth_loss, photometric_error, reprojection_errors
    from models.depth_net import DepthPrediction

    targets = [t for t in range(2, len(rgb) - 1) if walk_id[t - 2] == walk_id[t + 1]][::every]
    errors = {s: [] for s in SCALES}
    identity, sweep, optimised, start = [], [], [], []
    planes = plane_depths(0.02, 2.0, 32, spacing="log")
    for t in targets:
        valid = (depth[t] > 0) & (depth[t] <= sensor_range)
        if valid.sum() < 50:
            continue
        target = rgb[t][None]
        sources = torch.stack([rgb[t - 1], rgb[t - 2], rgb[t + 1]])[None]
        source_poses = torch.stack([poses[t - 1], poses[t - 2], poses[t + 1]])[None]
        truth = torch.where(depth[t] > 0, depth[t], torch.tensor(2.0))[None, None]
        for s in SCALES:
            e = reprojection_errors(truth * s, target, sources, poses[t][None], source_poses, K[None]).min(1).values[0]
            errors[s].append(float(e[valid].mean()))
        unwarped = photometric_error(sources[0], target.expand(3, -1, -1, -1)).min(0).values
        identity.append(float(unwarped[valid].mean()))
        hint, _ = plane_sweep_hint(target, sources, poses[t][None], source_poses, K[None], planes)
        relative = ((hint[0, 0] - depth[t]).abs() / depth[t])[valid]
        sweep.append((float(relative.mean()), float(relative.median())))
        # Gradient descent on the loss alone, from the range's middle, on a free depth map.
        constant = torch.full_like(truth, float((0.02 * 2.0) ** 0.5))
        logit = torch.logit(depth_to_position(constant, 0.02, 2.0, "log").clamp(1e-3, 1 - 1e-3)).requires_grad_(True)
        optimiser = torch.optim.Adam([logit], lr=0.05)
        for _ in range(optimise_steps):
            prediction = DepthPrediction(disparities=(torch.sigmoid(logit),), depth=constant, cost=torch.zeros(1))
            loss = depth_loss(prediction, target, sources, poses[t][None], source_poses, K[None], 0.02, 2.0,
                              spacing="log", automask=True)
            optimiser.zero_grad()
            loss.total.backward()
            optimiser.step()
        found = position_to_depth(torch.sigmoid(logit).detach()[0, 0], 0.02, 2.0, "log")
        optimised.append(float(((found - depth[t]).abs() / depth[t])[valid].mean()))
        start.append(float(((constant[0, 0] - depth[t]).abs() / depth[t])[valid].mean()))
    return {"frames": len(start), "error": {s: float(np.mean(v)) for s, v in errors.items()},
            "identity": float(np.mean(identity)), "sweep_mean": float(np.mean([a for a, _ in sweep])),
            "sweep_median": float(np.mean([b for _, b in sweep])), "start": float(np.mean(start)),
            "optimised": float(np.mean(optimised))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--scenes", default="monuments", choices=["monuments", "procedural"])
    parser.add_argument("--walks", type=int, default=2)
    parser.add_argument("--moves", type=int, default=12)
    parser.add_argument("--every", type=int, default=25, help="every k-th target frame")
    parser.add_argument("--optimise-steps", type=int, default=150)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    from scenes.config import ScenesConfig
    from scenes.scene import load_scenes

    preset = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/preset/{args.preset}.yaml"), resolve=True)
    section = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/scene/{args.scenes}.yaml"), resolve=True)
    began = time.perf_counter()
    rows = {}
    for supersample in (1, 2):
        camera = dict(preset["camera"], supersample=supersample)
        scenes = load_scenes(ScenesConfig.from_dict(section, camera))
        collected = [windows(s, args.walks, args.moves, preset["explorer"]["frames_per_step"], 0) for s in scenes]
        K = torch.from_numpy(scenes[0].K.astype(np.float32))
        parts = [measure(*c, K, args.every, preset["explorer"]["sensor_range"], args.optimise_steps) for c in collected]
        frames = np.array([p["frames"] for p in parts], dtype=np.float64)

        def mean(key, sub=None, *, parts=parts, frames=frames):
            values = [p[key][sub] if sub is not None else p[key] for p in parts]
            return float(np.sum(np.array(values) * frames) / frames.sum())

        rows[supersample] = {"frames": int(frames.sum()), **{f"error x{s}": mean("error", s) for s in SCALES},
                             "error, no warp": mean("identity"), "sweep abs rel mean": mean("sweep_mean"),
                             "sweep abs rel median": mean("sweep_median"), "constant start abs rel": mean("start"),
                             "loss-only descent abs rel": mean("optimised")}
    print(f"| measure ({args.scenes}, frame-weighted mean) | plain RGB | supersampled 2x2 |")
    print("| --- | --- | --- |")
    for key in rows[1]:
        print(f"| {key} | {rows[1][key]:.3f} | {rows[2][key]:.3f} |" if key != "frames"
              else f"| frames | {rows[1][key]} | {rows[2][key]} |")
    print(f"({time.perf_counter() - began:.0f} s)")
    print("command: python " + " ".join(shlex.quote(a) for a in [str(Path(sys.argv[0]))] + sys.argv[1:]))


if __name__ == "__main__":
    main()
