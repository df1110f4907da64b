"""The depth network learns from rendered frames, self-supervised only: trained on one flight
through a procedural scene with the photometric loss (the cpu preset's recipe at a small
size), it is checked on another flight against the renderer's depth, which no loss sees."""

import time

import numpy as np
import torch

from models.config import DepthNetConfig
from models.cost_volume import plane_depths
from models.depth_hints import plane_sweep_hint
from models.depth_loss import depth_loss
from models.depth_net import DepthNet
from scenes.config import ScenesConfig
from scenes.scene import load_scenes

RECIPE = DepthNetConfig(encoder_width=16, decoder_channels=(8, 16, 16, 32, 64), num_planes=16, d_min=0.02,
                        d_max=2.0, plane_spacing="log", output_spacing="log", photometric_cost=True,
                        automask=True, hint_planes=16)


def flight(scene, start: int, moves: int, rng):
    """Frames of a random walk: (rgb (F, 3, H, W) in [0, 1], world_T_cam normalised (F, 4, 4),
    true depth normalised (F, H, W), 0 where nothing is hit)."""
    scale = scene.box.diagonal
    pose, poses = start, [scene.pose_grid.world_T_cam(start)]
    for _ in range(moves):
        following = int(rng.choice(scene.neighbours(pose)))
        poses.extend(scene.fly(pose, following, 4))
        pose = following
    frames = [scene.render(p) for p in poses]
    rgb = torch.from_numpy(np.stack([f.rgb for f in frames])).permute(0, 3, 1, 2).float() / 255
    world_T_cam = np.stack(poses).copy()
    world_T_cam[:, :3, 3] /= scale
    depth = np.stack([np.where(f.mask, f.depth / scale, 0.0) for f in frames]).astype(np.float32)
    return rgb, torch.from_numpy(world_T_cam.astype(np.float32)), torch.from_numpy(depth)


def windows(rgb, poses, ts, K):
    ts = np.asarray(ts)
    frames = torch.stack([rgb[ts - 2], rgb[ts - 1], rgb[ts], rgb[ts + 1]], 1)
    cams = torch.stack([poses[ts - 2], poses[ts - 1], poses[ts], poses[ts + 1]], 1)
    return frames, cams, K.expand(len(ts), 3, 3)


def abs_rel(net, rgb, poses, depth, K):
    net.eval()
    ts = np.arange(2, len(rgb) - 1)
    frames, cams, Ks = windows(rgb, poses, ts, K)
    with torch.no_grad():
        predicted = net(frames[:, 2], frames[:, :2], cams[:, 2], cams[:, :2], Ks).depth[:, 0]
    truth = depth[ts]
    valid = (truth > 0) & (truth <= 1.0)
    net.train()
    return float(((predicted - truth).abs() / truth.clamp_min(1e-6))[valid].mean())


def test_depth_learns_from_rendered_frames_without_ground_truth():
    began = time.perf_counter()
    torch.manual_seed(0)
    scene = load_scenes(ScenesConfig.from_dict(
        {"procedural": [{"family": "castle", "seed": 3}]},
        {"height": 36, "width": 64, "grid_poses": 2000, "supersample": 2}))[0]
    rng = np.random.default_rng(0)
    train = flight(scene, int(scene.start_poses[0]), 10, rng)
    held_out = flight(scene, int(scene.start_poses[1]), 6, rng)
    K = torch.from_numpy(scene.K.astype(np.float32))
    net = DepthNet(RECIPE)
    optimiser = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=0.01)
    before = abs_rel(net, *held_out, K)
    planes = plane_depths(RECIPE.d_min, RECIPE.d_max, RECIPE.hint_planes, spacing="log")
    rgb, poses, _ = train            # the renderer's depth of the training flight is never read
    for _ in range(STEPS):
        ts = rng.integers(2, len(rgb) - 1, size=4)
        frames, cams, Ks = windows(rgb, poses, ts, K)
        sources = torch.cat([frames[:, :2], frames[:, 3:]], 1)
        source_cams = torch.cat([cams[:, :2], cams[:, 3:]], 1)
        prediction = net(frames[:, 2], frames[:, :2], cams[:, 2], cams[:, :2], Ks)
        hint = plane_sweep_hint(frames[:, 2], sources, cams[:, 2], source_cams, Ks, planes) \
            if RECIPE.hint_planes else None
        loss = depth_loss(prediction, frames[:, 2], sources, cams[:, 2], source_cams, Ks, RECIPE.d_min,
                          RECIPE.d_max, spacing=RECIPE.output_spacing, automask=RECIPE.automask, hint=hint)
        optimiser.zero_grad()
        loss.total.backward()
        optimiser.step()
    after = abs_rel(net, *held_out, K)
    print(f"held-out abs rel {before:.3f} -> {after:.3f} in {time.perf_counter() - began:.0f} s")
    assert after < THRESHOLD * before, (before, after)


STEPS = 150
THRESHOLD = 0.7
