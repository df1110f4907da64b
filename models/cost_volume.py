"""Plane-sweep cost volume (pure function)."""

from __future__ import annotations

import torch
from torch.nn import functional as F

from .geometry import plane_sweep_grids, scale_intrinsics


def plane_depths(d_min: float, d_max: float, num_planes: int, dtype=torch.float32,
                 device=None) -> torch.Tensor:
    """(D,) depths linearly spaced in [d_min, d_max] (paper: "linearly spaced")."""
    return torch.linspace(d_min, d_max, num_planes, dtype=dtype, device=device)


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
