"""How close to the truth the depth network's self-supervised objective lets any depth get, on
the evaluation scenes (a diagnostic that reads the renderer's depth, never a training signal).

On seeded flights (benchmarks/bench_depth.py's walks, cpu preset renders: RGB supersampled), each
target frame t with the loss's sources t-2, t-1 (the network's) and t+1:
- the objective's own optimum, per pixel: the depth, among `--planes` log-spaced planes over the
  network's range **and the true depth itself**, with the lowest photometric error (the loss's
  term: min over sources of 0.85 (1 - SSIM) / 2 + 0.15 L1). Any depth map the loss drives a
  network to can only beat this map's abs rel through what the loss does not say (its
  smoothness term, the network's own prior). Also with the errors averaged over 5 x 5 pixels
  before the choice (a locally smooth optimum);
- the same choice among the planes alone (a plane sweep: what Depth Hints can propose), per
  pixel and 5 x 5;
- with the weights given: the network's abs rel, and the share of its wrong pixels
  (|d - d*| / d* > 0.25) where the loss prefers the network's depth to the truth, which no
  optimiser of this loss can correct;
- the loss's value at the truth and at the network's depth (auto-masked: per pixel the lower of
  the warped and the unwarped error, as Monodepth2's auto-masking weighs it).
Pixels: those the renderer hits within the sensor range.

With --bins, the same maps pooled over all pixels and split by true depth (normalised by the
box diagonal): each bin's share of the pixels, its abs rel per map, what it adds to the
pixel-pooled mean, and the share of its pixels whose true point lands in none of the loss's
source images (the photometric error there does not depend on the depth, so no map the loss
chooses is constrained).

    python benchmarks/depth_objective_bound.py --weights weights/macarons-cpu.pt --scenes monuments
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
import torch.nn.functional as F  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402


def _relative(depth, truth, valid):
    rel = ((depth - truth).abs() / truth)[valid]
    ratio = torch.maximum(depth / truth, truth / depth)[valid]
    return float(rel.mean()), float(rel.median()), float((ratio < 1.25).float().mean())


BIN_EDGES = (0.0, 0.05, 0.1, 0.2, 0.4, 10.0)
BIN_MAPS = ("optimum", "optimum_5x5", "sweep_5x5", "network")


def frame_measures(net, rgb, poses, depth, t, K, planes, sensor_range, m) -> dict | None:
    from models.depth_loss import photometric_error, reprojection_errors
    from models.geometry import warp_grid

    valid = (depth[t] > 0) & (depth[t] <= sensor_range)
    if valid.sum() < 50:
        return None
    target, target_pose = rgb[t][None], poses[t][None]
    previous = [t - m + j for j in range(m)]
    loss_sources = torch.stack([rgb[i] for i in previous + [t + 1]])[None]
    loss_poses = torch.stack([poses[i] for i in previous + [t + 1]])[None]
    truth = torch.where(valid, depth[t], torch.tensor(1.0))

    def error(d):
        errors = reprojection_errors(d[None, None], target, loss_sources, target_pose, loss_poses, K[None])
        return errors.min(1).values[0]

    candidates = torch.cat([planes[:, None, None].expand(-1, *truth.shape), truth[None]])
    errors = torch.stack([error(d) for d in candidates])                     # (P + 1, H, W)
    smooth = F.avg_pool2d(errors[:, None], 5, stride=1, padding=2, count_include_pad=False)[:, 0]
    planes_only = len(planes)
    maps = {"optimum": candidates.gather(0, errors.argmin(0)[None])[0],
            "optimum_5x5": candidates.gather(0, smooth.argmin(0)[None])[0],
            "sweep": candidates.gather(0, errors[:planes_only].argmin(0)[None])[0],
            "sweep_5x5": candidates.gather(0, smooth[:planes_only].argmin(0)[None])[0]}
    out = {key: _relative(value, truth, valid) for key, value in maps.items()}
    count = loss_sources.shape[1]
    _, lands = warp_grid(truth[None].expand(count, -1, -1), target_pose.expand(count, -1, -1), loss_poses[0],
                         K[None].expand(count, -1, -1))
    if net is not None:
        with torch.no_grad():
            predicted = net(target, torch.stack([rgb[i] for i in previous])[None], target_pose,
                            torch.stack([poses[i] for i in previous])[None], K[None]).depth[0, 0]
        e_net, e_truth = error(predicted), errors[-1]
        unwarped = photometric_error(loss_sources[0], target.expand(loss_sources.shape[1], -1, -1, -1)).min(0).values
        wrong = valid & (((predicted - truth).abs() / truth) > 0.25)
        out.update(network=_relative(predicted, truth, valid),
                   prefers_wrong=float((e_net < e_truth)[wrong].float().mean()) if wrong.any() else 0.0,
                   wrong_share=float(wrong.sum() / valid.sum()),
                   loss_truth=float(torch.minimum(e_truth, unwarped)[valid].mean()),
                   loss_network=float(torch.minimum(e_net, unwarped)[valid].mean()))
        maps["network"] = predicted
    out["pixels"] = {"truth": truth[valid].numpy(), "unseen": (~lands.any(0))[valid].numpy(),
                     **{key: maps[key][valid].numpy() for key in BIN_MAPS if key in maps}}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="a weights file (optional: the network's measures)")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--scenes", default="monuments", choices=["monuments", "procedural"])
    parser.add_argument("--walks", type=int, default=2)
    parser.add_argument("--moves", type=int, default=12)
    parser.add_argument("--every", type=int, default=4, help="every k-th target frame")
    parser.add_argument("--planes", type=int, default=64)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--bins", action="store_true", help="the per-true-depth breakdown")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    from bench_depth_signal import windows
    from models.config import ModelsConfig
    from models.cost_volume import plane_depths
    from models.networks import Networks
    from scenes.config import ScenesConfig
    from scenes.scene import load_scenes

    preset = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/preset/{args.preset}.yaml"), resolve=True)
    section = OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/scene/{args.scenes}.yaml"), resolve=True)
    models = ModelsConfig.from_dict(preset["models"])
    cfg = models.depth
    net = None if args.weights is None else Networks.load(args.weights, models, preset.get("preset_name")).depth.eval()
    planes = plane_depths(cfg.d_min, cfg.d_max, args.planes, spacing="log")
    sensor_range, n = preset["explorer"]["sensor_range"], preset["explorer"]["frames_per_step"]
    m = cfg.num_sources
    began = time.perf_counter()
    per_scene = {}
    for scene in load_scenes(ScenesConfig.from_dict(section, preset["camera"])):
        rgb, poses, depth, walk_id = windows(scene, args.walks, args.moves, n, 0)
        K = torch.from_numpy(scene.K.astype(np.float32))
        targets = [t for t in range(m, len(rgb) - 1) if walk_id[t - m] == walk_id[t + 1]][::args.every]
        rows = [r for t in targets if (r := frame_measures(net, rgb, poses, depth, t, K, planes, sensor_range, m))]
        per_scene[scene.name] = rows
        line = _summary(rows)
        print(f"{scene.name:40s} " + "  ".join(f"{k} {v}" for k, v in line.items()), flush=True)
    everything = [r for rows in per_scene.values() for r in rows]
    print("\n| measure (mean over frames; abs rel mean / median / delta1) | value |\n| --- | --- |")
    for key, value in _summary(everything).items():
        print(f"| {key} | {value} |")
    if args.bins:
        print_bins(everything)
    print(f"({len(everything)} frames, {time.perf_counter() - began:.0f} s)")
    print("command: python " + " ".join(shlex.quote(a) for a in [str(Path(sys.argv[0]))] + sys.argv[1:]))


def print_bins(rows: list[dict]) -> None:
    """The pixel-pooled breakdown by true depth (--bins)."""
    pooled = {key: np.concatenate([r["pixels"][key] for r in rows]) for key in rows[0]["pixels"]}
    truth = pooled["truth"]
    names = [key for key in BIN_MAPS if key in pooled]
    relative = {key: np.abs(pooled[key] - truth) / truth for key in names}
    print("\n| true depth | share of pixels | true point in no source | "
          + " | ".join(f"{key}: abs rel (adds to the mean)" for key in names) + " |")
    print("| --- | --- | --- | " + " | ".join("---" for _ in names) + " |")
    for low, high in zip(BIN_EDGES[:-1], BIN_EDGES[1:]):
        inside = (truth >= low) & (truth < high)
        if not inside.any():
            continue
        cells = [f"{relative[key][inside].mean():.3f} ({relative[key][inside].sum() / len(truth):.3f})"
                 for key in names]
        print(f"| [{low}, {high}) | {inside.mean():.3f} | {pooled['unseen'][inside].mean():.3f} | "
              + " | ".join(cells) + " |")
    cells = [f"{relative[key].mean():.3f}" for key in names]
    print(f"| all (pixel-pooled) | 1 | {pooled['unseen'].mean():.3f} | " + " | ".join(cells) + " |")


def _summary(rows: list[dict]) -> dict:
    if not rows:
        return {"frames": 0}
    out = {"frames": len(rows)}
    for key in ("optimum", "optimum_5x5", "sweep", "sweep_5x5", "network"):
        if key in rows[0]:
            values = np.array([r[key] for r in rows])
            out[key] = "/".join(f"{v:.3f}" for v in values.mean(axis=0))
    for key in ("prefers_wrong", "wrong_share", "loss_truth", "loss_network"):
        if key in rows[0]:
            out[key] = f"{np.mean([r[key] for r in rows]):.3f}"
    return out


if __name__ == "__main__":
    main()
