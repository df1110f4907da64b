"""Self-supervised depth loss (Monodepth2 / ManyDepth photometric reprojection).

Pure functions. For each of the 4 disparity scales, the disparity is
upsampled to full resolution, turned into depth, and every source frame (the
m previous frames and the next one) is warped into the target with the known
poses; per pixel the minimum over sources of
``a (1 - SSIM)/2 + (1 - a) L1`` is kept (a = 0.85). Edge-aware smoothness of
the mean-normalised disparity, at the scale's own resolution, is added with
weight ``w / 2**scale``. The total is the mean over scales.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.nn import functional as F

from .loss_kernels import box_mean3, in_reference
from .depth_net import DepthPrediction, disparity_to_depth
from .geometry import sampling_grid, warp_grid


def _reflect_padded(x: torch.Tensor) -> torch.Tensor:
    """x (..., C, H, W) with one reflected pixel on each side of its last two dims."""
    padded = F.pad(x.reshape(-1, *x.shape[-3:]), (1, 1, 1, 1), mode="reflect")
    return padded.reshape(*x.shape[:-2], *padded.shape[-2:])


def target_statistics(y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The half of ssim that only depends on the target y (..., C, H, W): (y reflection-padded,
    mean and variance of its 3x3 windows). The same for every image compared with y (each
    source, each scale, each plane of a sweep), so callers compute it once."""
    y = _reflect_padded(y)
    mu_y = box_mean3(y)
    return y, mu_y, box_mean3(y * y) - mu_y ** 2


def ssim(x: torch.Tensor, y: torch.Tensor, target: tuple | None = None) -> torch.Tensor:
    """Per-pixel SSIM (..., C, H, W) of two images, 3x3 reflection-padded windows; x and y
    broadcast (y may be (B, 1, C, H, W) against x's (B, s, C, H, W)). target: y's
    target_statistics, when the caller has them."""
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    if target is None or in_reference():
        target = target_statistics(y.expand_as(x) if in_reference() else y)
    y, mu_y, sigma_y = target
    x = _reflect_padded(x)
    mu_x = box_mean3(x)
    if _needs_graph(x, y) or x.shape != torch.broadcast_shapes(x.shape, y.shape):
        sigma_x = box_mean3(x * x) - mu_x ** 2
        sigma_xy = box_mean3(x * y) - mu_x * mu_y
        numerator = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
        denominator = (mu_x ** 2 + mu_y ** 2 + c1) * (sigma_x + sigma_y + c2)
        return numerator / denominator
    # The same operations in place, in the same order (the same values bit for bit): what the
    # Depth Hints sweep runs 32 times per window without a gradient; half the memory traffic.
    sigma_x = box_mean3(x * x).sub_(mu_x ** 2)
    sigma_xy = box_mean3(x.mul_(y)).sub_(mu_x * mu_y)
    numerator = (2 * mu_x).mul_(mu_y).add_(c1).mul_(sigma_xy.mul_(2).add_(c2))
    return numerator.div_(mu_x.pow_(2).add_(mu_y ** 2).add_(c1).mul_(sigma_x.add_(sigma_y).add_(c2)))


def _needs_graph(*tensors: torch.Tensor) -> bool:
    """Whether autograd records operations on these tensors (then nothing may run in place),
    or models.loss_kernels.reference() asks for the old, out-of-place kernels."""
    return in_reference() or (torch.is_grad_enabled() and any(t.requires_grad for t in tensors))


def photometric_error(predicted: torch.Tensor, target: torch.Tensor,
                      ssim_weight: float = 0.85, target_stats: tuple | None = None) -> torch.Tensor:
    """Per-pixel error (..., H, W): a (1 - SSIM)/2 + (1 - a) L1, averaged over channels (dim -3);
    predicted and target broadcast. target_stats: target_statistics(target), when known."""
    if in_reference():
        target = target.expand(torch.broadcast_shapes(predicted.shape, target.shape)).contiguous()
    if _needs_graph(predicted, target):
        l1 = (predicted - target).abs().mean(dim=-3)
        dissimilarity = ((1.0 - ssim(predicted, target, target_stats)) / 2.0).clamp(0.0, 1.0).mean(dim=-3)
        return ssim_weight * dissimilarity + (1.0 - ssim_weight) * l1
    l1 = (predicted - target).abs_().mean(dim=-3)
    dissimilarity = ssim(predicted, target, target_stats).neg_().add_(1.0).div_(2.0).clamp_(0.0, 1.0).mean(dim=-3)
    return dissimilarity.mul_(ssim_weight).add_(l1.mul_(1.0 - ssim_weight))


def edge_aware_smoothness_terms(disparity: torch.Tensor, rgb: torch.Tensor):
    """Gradients of disparity (B, 1, H, W) damped by image edges of rgb (B, 3, H, W).

    Returns ``(dx (B, 1, H, W-1), dy (B, 1, H-1, W))`` of
    ``|d disparity| * exp(-mean_c |d rgb|)``.
    """
    grad_disp_x = (disparity[..., :, :-1] - disparity[..., :, 1:]).abs()
    grad_disp_y = (disparity[..., :-1, :] - disparity[..., 1:, :]).abs()
    grad_img_x = (rgb[..., :, :-1] - rgb[..., :, 1:]).abs().mean(dim=1, keepdim=True)
    grad_img_y = (rgb[..., :-1, :] - rgb[..., 1:, :]).abs().mean(dim=1, keepdim=True)
    return grad_disp_x * torch.exp(-grad_img_x), grad_disp_y * torch.exp(-grad_img_y)


def smoothness_loss(disparity: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
    """Edge-aware smoothness of the mean-normalised disparity (scalar)."""
    normalised = disparity / disparity.mean(dim=(2, 3), keepdim=True).clamp_min(1e-7)
    dx, dy = edge_aware_smoothness_terms(normalised, rgb)
    return dx.mean() + dy.mean()


@dataclass(frozen=True)
class DepthLoss:
    """total: scalar to minimise; photometric, smoothness: (4,) per scale (detached);
    kept: share of target pixels the photometric term supervises (1 without auto-masking);
    hinted: share of target pixels (finest scale) where the hint reprojected better and was
    followed (0 without hints)."""

    total: torch.Tensor
    photometric: torch.Tensor
    smoothness: torch.Tensor
    kept: float = 1.0
    hinted: float = 0.0


def reprojection_errors(depth: torch.Tensor, target_rgb: torch.Tensor, source_rgb: torch.Tensor,
                        target_world_T_cam: torch.Tensor, source_world_T_cam: torch.Tensor,
                        K: torch.Tensor, ssim_weight: float = 0.85, target_stats: tuple | None = None) -> torch.Tensor:
    """Photometric error (B, s, H, W) of each source warped into the target with depth.

    depth (B, 1, H, W); target_rgb (B, 3, H, W); source_rgb (B, s, 3, H, W);
    poses (B, 4, 4), (B, s, 4, 4); K (B, 3, 3) at the image resolution.
    Pixels that fall outside a source sample its border (Monodepth2).
    target_stats: target_statistics(target_rgb[:, None]), for callers that warp the same
    target many times (the same values as without).
    """
    batch, sources, _, height, width = source_rgb.shape
    # Border padding samples every pixel, so which pixels land inside a source is not needed.
    warp = warp_grid if in_reference() else sampling_grid
    grid, _ = warp(depth[:, 0, None].expand(batch, sources, height, width),
                   target_world_T_cam[:, None], source_world_T_cam, K[:, None])
    warped = F.grid_sample(source_rgb.flatten(0, 1), grid.flatten(0, 1), mode="bilinear",
                           padding_mode="border", align_corners=False)
    return photometric_error(warped.unflatten(0, (batch, sources)), target_rgb[:, None], ssim_weight, target_stats)


def depth_loss(prediction: DepthPrediction, target_rgb: torch.Tensor, source_rgb: torch.Tensor,
               target_world_T_cam: torch.Tensor, source_world_T_cam: torch.Tensor,
               K: torch.Tensor, d_min: float, d_max: float, ssim_weight: float = 0.85,
               smoothness_weight: float = 0.001, spacing: str = "inverse",
               automask: bool = False, hint: tuple[torch.Tensor, torch.Tensor] | None = None) -> DepthLoss:
    """The self-supervised loss of DepthNet's prediction for the target frame.

    source_rgb (B, s, 3, H, W) and source_world_T_cam (B, s, 4, 4) hold every
    frame to reproject: the m previous frames and the next one. spacing: how the
    network's disparities map to depth (its output_spacing).

    automask (Monodepth2): a pixel whose error against some unwarped source is lower
    than against every warped one (sky, flat colour, what moves with the camera) says
    nothing about depth; it is left out of the photometric term, which is what keeps
    sky from pulling depth anywhere without a renderer's mask.

    hint (Depth Hints): (depth (B, 1, H, W), error (B, H, W)) of a plane sweep
    (models/depth_hints.py); where its error is below the prediction's, |log depth - log hint|
    is added to that pixel's loss.
    """
    height, width = target_rgb.shape[-2:]
    photometric, smoothness = [], []
    keep = None
    hinted = 0.0
    target_stats = target_statistics(target_rgb[:, None])
    if automask:
        unwarped = photometric_error(source_rgb, target_rgb[:, None], ssim_weight, target_stats)
        # A constant margin breaks exact ties (flat sky) towards "no information".
        identity = unwarped.min(dim=1).values + 1e-5
    if hint is not None:
        hint_depth, hint_error = hint
        hint_log_depth = hint_depth.log()
    for scale, disparity in enumerate(prediction.disparities):
        full = F.interpolate(disparity, size=(height, width), mode="bilinear",
                             align_corners=False)
        depth = disparity_to_depth(full, d_min, d_max, spacing)
        errors = reprojection_errors(depth, target_rgb, source_rgb, target_world_T_cam,
                                     source_world_T_cam, K, ssim_weight, target_stats)
        reprojected = errors.min(dim=1).values
        best = reprojected
        if hint is not None:
            follow = (hint_error < reprojected).detach()
            if scale == 0:
                hinted = float(follow.to(best.dtype).mean())
            best = best + follow.to(best.dtype) * (depth.log() - hint_log_depth).abs()[:, 0]
        if automask:
            keep = (reprojected < identity).to(best.dtype).detach()
            photometric.append((best * keep).sum() / keep.sum().clamp_min(1.0))
        else:
            photometric.append(best.mean())
        rgb_scaled = F.interpolate(target_rgb, size=disparity.shape[-2:], mode="bilinear",
                                   align_corners=False)
        smoothness.append(smoothness_weight / 2 ** scale * smoothness_loss(disparity, rgb_scaled))
    photometric = torch.stack(photometric)
    smoothness = torch.stack(smoothness)
    total = (photometric + smoothness).mean()
    kept = 1.0 if keep is None else float(keep.mean())
    return DepthLoss(total=total, photometric=photometric.detach(),
                     smoothness=smoothness.detach(), kept=kept, hinted=hinted)
