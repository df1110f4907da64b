"""Depth Hints (Watson et al., ICCV 2019): a classical plane sweep that proposes a depth per
pixel, which the self-supervised loss follows only where it reprojects better than the
network's own depth. Pure functions.

The photometric loss only sees a pixel or two around the current depth: from a wrong start,
gradient descent on it does not find the right depth (optimising a free depth map from a
constant start on our renders makes abs rel worse, 0.85 -> 1.13). The sweep searches every
plane, so it gives the loss a way out of those local minima. Its winners are noisy where a
pixel matches many planes, which is why they are only followed where they beat the network.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .depth_loss import reprojection_errors, target_statistics


@torch.no_grad()
def plane_sweep_hint(target_rgb: torch.Tensor, source_rgb: torch.Tensor, target_world_T_cam: torch.Tensor,
                     source_world_T_cam: torch.Tensor, K: torch.Tensor, depths: torch.Tensor,
                     ssim_weight: float = 0.85, window: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """Winner-take-all depth over fronto-parallel planes of the loss's own photometric error.

    target_rgb (B, 3, H, W); source_rgb (B, s, 3, H, W); poses (B, 4, 4), (B, s, 4, 4);
    K (B, 3, 3); depths (D,). Per pixel and plane, the error is the minimum over sources
    of reprojection_errors (the loss's SSIM + L1). With window w > 1 (odd) the plane is chosen
    by that error averaged over the w x w pixels around (a classical SAD-window sweep: one
    pixel matches many planes, a patch fewer; on the monuments' renders the 5 x 5 winners are
    within 25 % of the truth on 0.86 of the pixels against 0.70 for single pixels, see
    benchmarks/depth_objective_bound.py). Returns ``(depth (B, 1, H, W), error (B, H, W))``:
    the winning plane's depth and the pixel's own (not averaged) error there, which the loss
    compares with the prediction's.
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be an odd number >= 1, got {window}")
    batch, _, height, width = target_rgb.shape
    like = {"dtype": target_rgb.dtype, "device": target_rgb.device}
    best_score = torch.full((batch, height, width), float("inf"), **like)
    best_error = torch.full((batch, height, width), float("inf"), **like)
    best_depth = torch.zeros((batch, 1, height, width), **like)
    target_stats = target_statistics(target_rgb[:, None])
    for depth in depths.tolist():
        plane = torch.full((batch, 1, height, width), depth, **like)
        error = reprojection_errors(plane, target_rgb, source_rgb, target_world_T_cam, source_world_T_cam,
                                    K, ssim_weight, target_stats).min(dim=1).values
        score = error if window == 1 else F.avg_pool2d(error[:, None], window, stride=1, padding=window // 2,
                                                       count_include_pad=False)[:, 0]
        better = score < best_score
        best_score = torch.where(better, score, best_score)
        best_error = torch.where(better, error, best_error)
        best_depth = torch.where(better[:, None], plane, best_depth)
    return best_depth, best_error
