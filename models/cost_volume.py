"""Plane-sweep cost volume (pure function)."""

from __future__ import annotations

import math

import torch
from torch.autograd.function import once_differentiable
from torch.nn import functional as F

from .loss_kernels import box_mean3, in_reference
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


class _MeanAbsDifference(torch.autograd.Function):
    """mean over dim 2 of |warped - target| (target broadcast), with the backward autograd would
    run for ``(warped - target).abs().mean(dim=2)``, the same values bit for bit, in fewer passes
    over the (B, m, C, D, h, w) volume: the gradient / C is divided before it is broadcast, and
    the target's gradient negated after its sum over sources and planes, not before (exact:
    rounding is symmetric in sign). The volume's L1 was a sixth of a depth update at the cpu
    preset; this takes a third of it off (benchmarks/bench_depth_update.py)."""

    @staticmethod
    def forward(ctx, warped, target):
        difference = warped - target
        ctx.save_for_backward(difference)
        ctx.target_shape = target.shape
        return difference.abs().mean(dim=2)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        (difference,) = ctx.saved_tensors
        grad_warped = (grad / difference.shape[2]).unsqueeze(2) * difference.sgn()
        if not ctx.needs_input_grad[1]:
            return grad_warped, None
        reduced = [d for d, (n, t) in enumerate(zip(grad_warped.shape, ctx.target_shape)) if t == 1 and n != 1]
        return grad_warped, -grad_warped.sum(dim=reduced, keepdim=True)


def _mean_abs_difference(warped: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(warped - target).abs().mean(dim=2); as written under models.loss_kernels.reference()."""
    if in_reference():
        return (warped - target).abs().mean(dim=2)
    if torch.is_grad_enabled() and (warped.requires_grad or target.requires_grad):
        return _MeanAbsDifference.apply(warped, target)
    return (warped - target).abs_().mean(dim=2)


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
    distance = _mean_abs_difference(warped, target_features[:, None, :, None])   # (B, m, D, h, w)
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
    cost = box_mean3(F.pad(cost, (1, 1, 1, 1), mode="replicate"))
    seen = F.adaptive_max_pool2d(seen.to(cost.dtype), out_size) > 0
    return F.adaptive_avg_pool2d(cost, out_size), seen
