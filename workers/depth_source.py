"""Where an explorer's depth maps come from: the depth network (RGB only) or, for the
"perfect depth" ablation and tests that say so, the renderer's ground truth.

Both return z-depth in normalised units (scene lengths / box diagonal) with 0 where
the map says nothing. The network source reads Frame.rgb and poses only.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import torch

from models.depth_net import DepthNet
from models.device import module_device
from scenes.types import Frame


def rgb_tensor(rgb: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, H, W) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).to(torch.float32) / 255.0


class DepthSource(ABC):
    """needs_sources: frames without enough previous frames get no depth."""

    needs_sources: bool = True
    reads_ground_truth: bool = False
    # Depths at or beyond this say nothing (normalised units); the sensor range also applies.
    far_limit: float = float("inf")

    @abstractmethod
    def depth(self, frame: Frame, world_T_cam: np.ndarray, sources: list[tuple[torch.Tensor, np.ndarray]],
              K: np.ndarray, scale: float) -> np.ndarray | None:
        """(H, W) float32 normalised depth of `frame` seen from world_T_cam (normalised),
        given earlier (rgb (3, H, W), world_T_cam) frames, oldest first; None: no depth."""


class NetworkDepth(DepthSource):
    """The depth network on the target and its last m sources (fewer at a trajectory's
    very first frames, at least one)."""

    # The network's farthest planes are where sky and unmatched pixels end up (disparity
    # near 0); trusting them would carve the sky into matter or grow walls in it.
    FAR_FRACTION = 0.98

    def __init__(self, net: DepthNet):
        self.net = net
        self.far_limit = self.FAR_FRACTION * net.cfg.d_max

    @torch.no_grad()
    def depth(self, frame, world_T_cam, sources, K, scale):
        if not sources:
            return None
        sources = sources[-self.net.cfg.num_sources:]
        # The inputs go where the network is (a no-op on the CPU); the depth map comes back.
        device = module_device(self.net)
        target = rgb_tensor(frame.rgb)[None].to(device)
        source_rgb = torch.stack([rgb for rgb, _ in sources])[None].to(device)
        source_poses = torch.from_numpy(np.stack([pose for _, pose in sources]).astype(np.float32))[None].to(device)
        prediction = self.net(target, source_rgb,
                              torch.from_numpy(world_T_cam.astype(np.float32))[None].to(device), source_poses,
                              torch.from_numpy(K.astype(np.float32))[None].to(device))
        return prediction.depth[0, 0].cpu().numpy().astype(np.float32)


class GroundTruthDepth(DepthSource):
    """The renderer's z-depth (the paper's MACARONS-NBV / perfect-depth setting)."""

    needs_sources = False
    reads_ground_truth = True

    def depth(self, frame, world_T_cam, sources, K, scale):
        depth = np.asarray(frame.depth, dtype=np.float64) / scale
        return np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
