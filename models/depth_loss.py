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

from .depth_net import DepthPrediction, disparity_to_depth
from .geometry import warp_grid


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-pixel SSIM (B, C, H, W) of two images, 3x3 reflection-padded windows."""
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x = F.avg_pool2d(x, 3, 1)
    mu_y = F.avg_pool2d(y, 3, 1)
    sigma_x = F.avg_pool2d(x * x, 3, 1) - mu_x ** 2
    sigma_y = F.avg_pool2d(y * y, 3, 1) - mu_y ** 2
    sigma_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    numerator = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
    denominator = (mu_x ** 2 + mu_y ** 2 + c1) * (sigma_x + sigma_y + c2)
    return numerator / denominator


def photometric_error(predicted: torch.Tensor, target: torch.Tensor,
                      ssim_weight: float = 0.85) -> torch.Tensor:
    """Per-pixel error (B, H, W): a (1 - SSIM)/2 + (1 - a) L1, averaged over channels."""
    l1 = (predicted - target).abs().mean(dim=1)
    dissimilarity = ((1.0 - ssim(predicted, target)) / 2.0).clamp(0.0, 1.0).mean(dim=1)
    return ssim_weight * dissimilarity + (1.0 - ssim_weight) * l1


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
                        K: torch.Tensor, ssim_weight: float = 0.85) -> torch.Tensor:
    """Photometric error (B, s, H, W) of each source warped into the target with depth.

    depth (B, 1, H, W); target_rgb (B, 3, H, W); source_rgb (B, s, 3, H, W);
    poses (B, 4, 4), (B, s, 4, 4); K (B, 3, 3) at the image resolution.
    Pixels that fall outside a source sample its border (Monodepth2).
    """
    batch, sources, _, height, width = source_rgb.shape
    grid, _ = warp_grid(depth[:, 0, None].expand(batch, sources, height, width),
                        target_world_T_cam[:, None], source_world_T_cam, K[:, None])
    warped = F.grid_sample(source_rgb.flatten(0, 1), grid.flatten(0, 1), mode="bilinear",
                           padding_mode="border", align_corners=False)
    target = target_rgb[:, None].expand_as(source_rgb).flatten(0, 1)
    return photometric_error(warped, target, ssim_weight).unflatten(0, (batch, sources))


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
    if automask:
        unwarped = photometric_error(source_rgb.flatten(0, 1),
                                     target_rgb[:, None].expand_as(source_rgb).flatten(0, 1),
                                     ssim_weight).unflatten(0, source_rgb.shape[:2])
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
                                     source_world_T_cam, K, ssim_weight)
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
