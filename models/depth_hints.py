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

from .depth_loss import reprojection_errors


@torch.no_grad()
def plane_sweep_hint(target_rgb: torch.Tensor, source_rgb: torch.Tensor, target_world_T_cam: torch.Tensor,
                     source_world_T_cam: torch.Tensor, K: torch.Tensor, depths: torch.Tensor,
                     ssim_weight: float = 0.85) -> tuple[torch.Tensor, torch.Tensor]:
    """Winner-take-all depth over fronto-parallel planes of the loss's own photometric error.

    target_rgb (B, 3, H, W); source_rgb (B, s, 3, H, W); poses (B, 4, 4), (B, s, 4, 4);
    K (B, 3, 3); depths (D,). Per pixel and plane, the error is the minimum over sources
    of reprojection_errors (the loss's SSIM + L1). Returns ``(depth (B, 1, H, W), error
    (B, H, W))``: the winning plane's depth and its error.
    """
    batch, _, height, width = target_rgb.shape
    like = {"dtype": target_rgb.dtype, "device": target_rgb.device}
    best_error = torch.full((batch, height, width), float("inf"), **like)
    best_depth = torch.zeros((batch, 1, height, width), **like)
    for depth in depths.tolist():
        plane = torch.full((batch, 1, height, width), depth, **like)
        error = reprojection_errors(plane, target_rgb, source_rgb, target_world_T_cam, source_world_T_cam,
                                    K, ssim_weight).min(dim=1).values
        better = error < best_error
        best_error = torch.where(better, error, best_error)
        best_depth = torch.where(better[:, None], plane, best_depth)
    return best_depth, best_error
