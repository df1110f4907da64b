"""The depth network: multi-view cost volume + ResNet18-style U-Net (ManyDepth-like,
with known poses as in the paper)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .blocks import initialise
from .config import DepthNetConfig
from .cost_volume import cost_volume, plane_depths
from .depth_encoder import DeepEncoder, DisparityDecoder, MatchingEncoder


def disparity_to_depth(disparity: torch.Tensor, d_min: float, d_max: float) -> torch.Tensor:
    """Sigmoid output in [0, 1] -> depth in [d_min, d_max] (linear in 1/depth, Monodepth2)."""
    low, high = 1.0 / d_max, 1.0 / d_min
    return 1.0 / (low + (high - low) * disparity)


def depth_to_disparity(depth: torch.Tensor, d_min: float, d_max: float) -> torch.Tensor:
    """Inverse of disparity_to_depth (clamped to [0, 1])."""
    low, high = 1.0 / d_max, 1.0 / d_min
    return ((1.0 / depth - low) / (high - low)).clamp(0.0, 1.0)


@dataclass(frozen=True)
class DepthPrediction:
    """Output of DepthNet.

    disparities: 4 tensors, finest first, (B, 1, H, W), (B, 1, ~H/2, ~W/2),
        (B, 1, ~H/4, ~W/4), (B, 1, ~H/8, ~W/8); sigmoid outputs in [0, 1].
    depth: (B, 1, H, W) z-depth in normalised units, in [d_min, d_max],
        from the finest disparity.
    cost: (B, D, H/4, W/4) the cost volume (lower = better match).
    """

    disparities: tuple
    depth: torch.Tensor
    cost: torch.Tensor


class DepthNet(nn.Module):
    """Depth of the target frame from it and m earlier frames with known poses.

    Positions (the poses' translations) are in normalised units (world / scene
    scale); d_min, d_max in the config are in the same units.
    """

    def __init__(self, cfg: DepthNetConfig):
        super().__init__()
        self.cfg = cfg
        width = cfg.encoder_width
        self.matching = MatchingEncoder(width)
        self.deep = DeepEncoder(width, cfg.num_planes)
        self.decoder = DisparityDecoder((width, width, 2 * width, 4 * width, 8 * width),
                                        cfg.decoder_channels)
        self.register_buffer("depths", plane_depths(cfg.d_min, cfg.d_max, cfg.num_planes),
                             persistent=False)
        initialise(self)

    def forward(self, target_rgb: torch.Tensor, source_rgb: torch.Tensor,
                target_world_T_cam: torch.Tensor, source_world_T_cam: torch.Tensor,
                K: torch.Tensor) -> DepthPrediction:
        """target_rgb (B, 3, H, W) in [0, 1]; source_rgb (B, m, 3, H, W);
        target_world_T_cam (B, 4, 4); source_world_T_cam (B, m, 4, 4); K (B, 3, 3)."""
        if target_rgb.dim() != 4 or target_rgb.shape[1] != 3:
            raise ValueError(f"target_rgb must be (B, 3, H, W), got {tuple(target_rgb.shape)}")
        batch, _, height, width = target_rgb.shape
        if source_rgb.dim() != 5 or source_rgb.shape[0] != batch or \
                source_rgb.shape[2:] != target_rgb.shape[1:]:
            raise ValueError(f"source_rgb must be (B, m, 3, H, W) matching the target, "
                             f"got {tuple(source_rgb.shape)}")
        sources = source_rgb.shape[1]
        if source_world_T_cam.shape != (batch, sources, 4, 4):
            raise ValueError(f"source_world_T_cam must be ({batch}, {sources}, 4, 4), "
                             f"got {tuple(source_world_T_cam.shape)}")
        if K.shape != (batch, 3, 3):
            raise ValueError(f"K must be ({batch}, 3, 3), got {tuple(K.shape)}")
        if target_world_T_cam.shape != (batch, 4, 4):
            raise ValueError(f"target_world_T_cam must be ({batch}, 4, 4), "
                             f"got {tuple(target_world_T_cam.shape)}")
        images = torch.cat([target_rgb[:, None], source_rgb], dim=1).flatten(0, 1)
        half, quarter = self.matching(images)
        half = half.unflatten(0, (batch, sources + 1))[:, 0]
        quarter = quarter.unflatten(0, (batch, sources + 1))
        target_quarter, source_quarter = quarter[:, 0], quarter[:, 1:]
        pose_dtype = torch.float32
        cost, _ = cost_volume(target_quarter, source_quarter, target_world_T_cam.to(pose_dtype),
                              source_world_T_cam.to(pose_dtype), K.to(pose_dtype),
                              (height, width), self.depths)
        reduced, eighth, sixteenth, deepest = self.deep(target_quarter, cost)
        disparities = self.decoder((half, reduced, eighth, sixteenth, deepest), (height, width))
        depth = disparity_to_depth(disparities[0], self.cfg.d_min, self.cfg.d_max)
        return DepthPrediction(disparities=disparities, depth=depth, cost=cost)
