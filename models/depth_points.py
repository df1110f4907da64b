"""From a predicted depth map to surface points (pure functions).

The paper removes pixels whose edge-aware smoothness value is large (strong
depth gradients away from image edges are likely wrong points), then
back-projects a random fraction of the remaining pixels.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

from .depth_loss import edge_aware_smoothness_terms
from .geometry import back_project


def smoothness_map(depth: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
    """Per-pixel edge-aware smoothness value (B, H, W) of depth maps (B, H, W).

    Uses the mean-normalised disparity (1/depth), the quantity of the training
    loss; the x and y terms of a pixel are those of its forward differences
    (the last row/column reuse their neighbour's).
    """
    valid = depth > 0
    disparity = torch.where(valid, 1.0 / depth.clamp_min(1e-12), torch.zeros_like(depth))
    mean = (disparity.sum(dim=(1, 2)) / valid.sum(dim=(1, 2)).clamp_min(1)).clamp_min(1e-12)
    normalised = (disparity / mean[:, None, None])[:, None]
    dx, dy = edge_aware_smoothness_terms(normalised, rgb)
    dx = F.pad(dx, (0, 1, 0, 0), mode="replicate")
    dy = F.pad(dy, (0, 0, 0, 1), mode="replicate")
    return (dx + dy)[:, 0]


def edge_filter_mask(depth: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
    """(B, H, W) bool: valid pixels whose smoothness value is <= mean + std of the image.

    depth (B, H, W) with 0 (or negative / non-finite) where there is no depth;
    rgb (B, 3, H, W) in [0, 1]. Statistics are over the valid pixels.
    """
    valid = torch.isfinite(depth) & (depth > 0)
    clean = torch.where(valid, depth, torch.zeros_like(depth))
    values = smoothness_map(clean, rgb)
    count = valid.sum(dim=(1, 2)).clamp_min(1)
    mean = (values * valid).sum(dim=(1, 2)) / count
    var = (((values - mean[:, None, None]) ** 2) * valid).sum(dim=(1, 2)) / count
    threshold = mean + var.sqrt()
    return valid & (values <= threshold[:, None, None])


def sample_surface_points(depth: torch.Tensor, world_T_cam: torch.Tensor, K: torch.Tensor,
                          mask: torch.Tensor, fraction: float,
                          generator: torch.Generator | None = None) -> torch.Tensor:
    """World points (M, 3) of a random fraction of one depth map's masked pixels.

    depth (H, W); world_T_cam (4, 4); K (3, 3); mask (H, W) bool.
    M = min(floor(fraction * H * W), mask.sum()): the fraction is of all pixels
    (REFERENCE: 5 % of 456 x 256 = 5,836), drawn without replacement among
    the kept ones with the given generator.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    height, width = depth.shape
    kept = mask.reshape(-1).nonzero().squeeze(1)
    count = min(int(fraction * height * width), kept.numel())
    order = torch.randperm(kept.numel(), generator=generator, device=depth.device)[:count]
    chosen = kept[order]
    points = back_project(depth, world_T_cam, K).reshape(-1, 3)
    return points[chosen]
