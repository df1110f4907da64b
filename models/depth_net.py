"""The depth network: multi-view cost volume + ResNet18-style U-Net (ManyDepth-like,
with known poses as in the paper)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from .blocks import initialise
from .config import DepthNetConfig
from .cost_volume import (
    cost_volume, depth_to_position, photometric_cost, plane_depths, plane_positions, position_to_depth,
)
from .depth_encoder import DeepEncoder, DisparityDecoder, MatchingEncoder


def disparity_to_depth(disparity: torch.Tensor, d_min: float, d_max: float,
                       spacing: str = "inverse") -> torch.Tensor:
    """Network output in [0, 1] (1 = nearest) -> depth in [d_min, d_max] along `spacing`
    ("inverse": linear in 1/depth, Monodepth2's disparity)."""
    return position_to_depth(disparity, d_min, d_max, spacing)


def depth_to_disparity(depth: torch.Tensor, d_min: float, d_max: float,
                       spacing: str = "inverse") -> torch.Tensor:
    """Inverse of disparity_to_depth (clamped to [0, 1])."""
    return depth_to_position(depth, d_min, d_max, spacing)


@dataclass(frozen=True)
class DepthPrediction:
    """Output of DepthNet.

    disparities: 4 tensors, finest first, (B, 1, H, W), (B, 1, ~H/2, ~W/2),
        (B, 1, ~H/4, ~W/4), (B, 1, ~H/8, ~W/8); sigmoid outputs in [0, 1], positions along
        the depth range (1 = d_min), mapped to depth by the config's output_spacing.
    depth: (B, 1, H, W) z-depth in normalised units, in [d_min, d_max],
        from the finest disparity.
    cost: (B, D, H/4, W/4) the cost volume (lower = better match).
    matched: (B, 1, H/4, W/4) the soft-argmin position of the cost volume (the explicit
        matching output the decoder refines), or None when soft_argmin is off.
    """

    disparities: tuple
    depth: torch.Tensor
    cost: torch.Tensor
    matched: torch.Tensor | None = None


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
        cost_channels = cfg.num_planes * (2 if cfg.photometric_cost else 1)
        self.deep = DeepEncoder(width, cost_channels)
        self.decoder = DisparityDecoder((width, width, 2 * width, 4 * width, 8 * width),
                                        cfg.decoder_channels)
        self.register_buffer("depths", plane_depths(cfg.d_min, cfg.d_max, cfg.num_planes,
                                                    spacing=cfg.plane_spacing), persistent=False)
        self.register_buffer("positions", plane_positions(cfg.num_planes), persistent=False)
        initialise(self)
        if cfg.soft_argmin:
            # Sharpness of the soft-argmin and the weights of the two costs, in log space so
            # they stay positive. The feature cost starts small: random features match noise.
            self.log_sharpness = nn.Parameter(torch.tensor(math.log(cfg.soft_argmin_sharpness)))
            self.log_feature_weight = nn.Parameter(torch.tensor(math.log(0.1)))
            self.log_photometric_weight = nn.Parameter(torch.tensor(0.0))
        # Every output starts at the middle of the range (with soft_argmin: at the matching
        # output, a residual of 0). Kaiming-initialised heads start saturated at one end, where
        # the sigmoid's gradient vanishes (measured: abs rel 6.9 at d_max on the monuments).
        for head in self.decoder.heads:
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)

    def depth_of(self, disparity: torch.Tensor) -> torch.Tensor:
        """Depth of a disparity output (any scale) under this network's plane spacing."""
        return disparity_to_depth(disparity, self.cfg.d_min, self.cfg.d_max, self.cfg.output_spacing)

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
        cost, seen = cost_volume(target_quarter, source_quarter, target_world_T_cam.to(pose_dtype),
                              source_world_T_cam.to(pose_dtype), K.to(pose_dtype),
                              (height, width), self.depths)
        costs = [cost]
        if self.cfg.photometric_cost:
            half_size = half.shape[-2:]
            target_half = F.interpolate(target_rgb, size=half_size, mode="area")
            source_half = F.interpolate(source_rgb.flatten(0, 1), size=half_size,
                                        mode="area").unflatten(0, (batch, sources))
            rgb_cost, rgb_seen = photometric_cost(target_half, source_half, target_world_T_cam.to(pose_dtype),
                                                  source_world_T_cam.to(pose_dtype), K.to(pose_dtype),
                                                  (height, width), self.depths, cost.shape[-2:])
            costs.append(rgb_cost)
            # Plane points no source sees carry no evidence: the soft-argmin skips them.
            seen = seen | rgb_seen
        reduced, eighth, sixteenth, deepest = self.deep(target_quarter, torch.cat(costs, dim=1))
        logits = self.decoder((half, reduced, eighth, sixteenth, deepest), (height, width))
        matched = None
        if self.cfg.soft_argmin:
            matched = self.soft_argmin(costs, seen)
            prior = torch.logit(matched.clamp(1e-4, 1.0 - 1e-4))
            logits = tuple(logit + F.interpolate(prior, size=logit.shape[-2:], mode="bilinear",
                                                 align_corners=False) for logit in logits)
        disparities = tuple(torch.sigmoid(logit) for logit in logits)
        depth = self.depth_of(disparities[0])
        return DepthPrediction(disparities=disparities, depth=depth, cost=cost, matched=matched)

    def soft_argmin(self, costs: list[torch.Tensor], seen: torch.Tensor) -> torch.Tensor:
        """(B, 1, h, w) expected plane position under softmax(-sharpness * weighted cost) over
        the planes some source sees (all planes, uniformly, where none is seen)."""
        total = costs[0] * self.log_feature_weight.exp()
        if len(costs) > 1:
            total = total + costs[1] * self.log_photometric_weight.exp()
        logits = -self.log_sharpness.exp() * total
        usable = seen | ~seen.any(dim=1, keepdim=True)
        logits = logits.masked_fill(~usable, float("-inf"))
        probabilities = torch.softmax(logits, dim=1)
        return (probabilities * self.positions.view(1, -1, 1, 1)).sum(dim=1, keepdim=True)
