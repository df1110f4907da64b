"""Plane-sweep cost volume (pure function)."""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F

from .geometry import plane_sweep_grids, scale_intrinsics


SPACINGS = ("linear", "inverse", "log")


def position_to_depth(position: torch.Tensor, d_min: float, d_max: float,
                      spacing: str = "inverse") -> torch.Tensor:
    """A position in [0, 1] along the depth range -> depth; 1 is d_min (nearest), 0 is d_max.

    "inverse": linear in 1/depth (Monodepth2's disparity); "log": linear in log depth (a constant
    relative step, what abs rel measures); "linear": linear in depth (the paper's planes).
    """
    if spacing == "inverse":
        low, high = 1.0 / d_max, 1.0 / d_min
        return 1.0 / (low + (high - low) * position)
    if spacing == "log":
        log_min, log_max = math.log(d_min), math.log(d_max)
        return torch.exp(log_max + (log_min - log_max) * position)
    if spacing == "linear":
        return d_max + (d_min - d_max) * position
    raise ValueError(f"spacing must be one of {SPACINGS}, got {spacing!r}")


def depth_to_position(depth: torch.Tensor, d_min: float, d_max: float,
                      spacing: str = "inverse") -> torch.Tensor:
    """Inverse of position_to_depth, clamped to [0, 1]."""
    if spacing == "inverse":
        low, high = 1.0 / d_max, 1.0 / d_min
        position = (1.0 / depth - low) / (high - low)
    elif spacing == "log":
        log_min, log_max = math.log(d_min), math.log(d_max)
        position = (torch.log(depth) - log_max) / (log_min - log_max)
    elif spacing == "linear":
        position = (depth - d_max) / (d_min - d_max)
    else:
        raise ValueError(f"spacing must be one of {SPACINGS}, got {spacing!r}")
    return position.clamp(0.0, 1.0)


def plane_positions(num_planes: int, dtype=torch.float32, device=None) -> torch.Tensor:
    """(D,) positions of the planes, nearest (1) first."""
    return torch.linspace(1.0, 0.0, num_planes, dtype=dtype, device=device)


def plane_depths(d_min: float, d_max: float, num_planes: int, dtype=torch.float32,
                 device=None, spacing: str = "linear") -> torch.Tensor:
    """(D,) increasing depths in [d_min, d_max], evenly spaced in `spacing` (paper: "linearly
    spaced"; log spacing gives every plane the same relative step)."""
    if spacing == "linear":
        return torch.linspace(d_min, d_max, num_planes, dtype=dtype, device=device)
    return position_to_depth(plane_positions(num_planes, torch.float64, device), d_min, d_max,
                             spacing).to(dtype)


def cost_volume(target_features: torch.Tensor, source_features: torch.Tensor,
                target_world_T_cam: torch.Tensor, source_world_T_cam: torch.Tensor,
                K: torch.Tensor, image_size: tuple[int, int], depths: torch.Tensor):
    """L1 feature distance per plane, averaged over the sources that see the pixel.

    target_features: (B, C, h, w); source_features: (B, m, C, h, w);
    poses (B, 4, 4) and (B, m, 4, 4); K (B, 3, 3) for the full image of
    size image_size = (H, W); depths (D,).
    Returns ``(cost (B, D, h, w), seen (B, D, h, w) bool)``: cost is the mean
    over channels of |f_target - warped f_source|, averaged over the sources
    whose image contains the plane point; 0 where no source sees it (seen False).
    """
    batch, sources, channels, height, width = source_features.shape
    K_feat = scale_intrinsics(K, width / image_size[1], height / image_size[0])
    grid, valid = plane_sweep_grids(depths, target_world_T_cam, source_world_T_cam, K_feat,
                                    height, width)
    planes = depths.shape[0]
    warped = F.grid_sample(
        source_features.reshape(batch * sources, channels, height, width),
        grid.reshape(batch * sources, planes * height, width, 2).to(source_features.dtype),
        mode="bilinear", padding_mode="zeros", align_corners=False,
    ).reshape(batch, sources, channels, planes, height, width)
    distance = (warped - target_features[:, None, :, None]).abs().mean(dim=2)   # (B, m, D, h, w)
    weight = valid.to(distance.dtype)
    count = weight.sum(dim=1)
    cost = (distance * weight).sum(dim=1) / count.clamp_min(1.0)
    return cost, count > 0


def photometric_cost(target_rgb: torch.Tensor, source_rgb: torch.Tensor,
                     target_world_T_cam: torch.Tensor, source_world_T_cam: torch.Tensor,
                     K: torch.Tensor, image_size: tuple[int, int], depths: torch.Tensor,
                     out_size: tuple[int, int]) -> torch.Tensor:
    """Plane-sweep cost on the images themselves (MonoRec's photometric cost beside learned
    features): per plane, the 3x3-window mean of |target - warped source| over RGB, averaged
    over the sources that see the pixel, then area-pooled to out_size.

    target_rgb (B, 3, h, w) and source_rgb (B, m, 3, h, w) at any resolution (h, w) of the
    image of size image_size, for which K (B, 3, 3) is given. Returns ``(cost (B, D, *out_size),
    seen (B, D, *out_size) bool)``; cost 0 where no source sees the plane point (seen False).
    It has no parameters: it gives the depth a matching signal from the first update on,
    before the features have learned anything.
    """
    # The images are features with three channels: the same sweep, then a 3x3 window.
    cost, seen = cost_volume(target_rgb, source_rgb, target_world_T_cam, source_world_T_cam, K, image_size,
                             depths)
    cost = F.avg_pool2d(F.pad(cost, (1, 1, 1, 1), mode="replicate"), 3, 1)
    seen = F.adaptive_max_pool2d(seen.to(cost.dtype), out_size) > 0
    return F.adaptive_avg_pool2d(cost, out_size), seen
