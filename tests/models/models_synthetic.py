"""Analytic textured planes rendered with the project's torch geometry (test helper).

Independent of the networks: a pixel's colour is a smooth multi-frequency
texture evaluated at the exact ray/plane intersection, its depth the exact z.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from models.geometry import intrinsics, pixel_rays
from scenes.camera import world_T_cam_from_pose


class TexturedPlanes:
    """Planes n . x = offset (unit normals), each with its own texture; nearest hit wins."""

    def __init__(self, normals, offsets, seed: int = 0, frequencies: int = 6, scale: float = 8.0):
        self.normals = torch.tensor(np.asarray(normals, dtype=np.float64))
        self.normals = self.normals / self.normals.norm(dim=-1, keepdim=True)
        self.offsets = torch.tensor(np.asarray(offsets, dtype=np.float64))
        generator = torch.Generator().manual_seed(seed)
        planes = self.normals.shape[0]
        self.waves = torch.randn(planes, 3, frequencies, 3, generator=generator,
                                 dtype=torch.float64) * scale
        self.phases = torch.rand(planes, 3, frequencies, generator=generator,
                                 dtype=torch.float64) * 2 * math.pi

    def render(self, world_T_cam: np.ndarray, height: int, width: int, fov_deg: float = 60.0):
        """(rgb (3, H, W) float32 in [0, 1], depth (H, W) float32, 0 where nothing is hit)."""
        pose = torch.tensor(world_T_cam, dtype=torch.float64)
        K = intrinsics(height, width, fov_deg, dtype=torch.float64)
        rays_cam = pixel_rays(height, width, K)                          # (H, W, 3), z = 1
        rays = rays_cam @ pose[:3, :3].T
        origin = pose[:3, 3]
        denom = rays @ self.normals.T                                    # (H, W, P)
        t = (self.offsets - origin @ self.normals.T) / torch.where(
            denom.abs() > 1e-12, denom, torch.full_like(denom, 1e-12))
        t = torch.where(t > 1e-9, t, torch.full_like(t, float("inf")))
        best_t, plane = t.min(dim=-1)
        hit = torch.isfinite(best_t)
        point = origin + rays * torch.where(hit, best_t, torch.zeros_like(best_t))[..., None]
        waves = self.waves[plane]                                        # (H, W, 3, F, 3)
        phases = self.phases[plane]                                      # (H, W, 3, F)
        values = torch.sin((waves * point[..., None, None, :]).sum(-1) + phases).mean(-1)
        rgb = (0.5 + 0.45 * values / values.abs().amax().clamp_min(1e-9)) * hit[..., None]
        depth = torch.where(hit, best_t, torch.zeros_like(best_t))      # ray z = 1 -> t is depth
        return rgb.permute(2, 0, 1).float(), depth.float()


def look_pose(position, elevation_deg: float, azimuth_deg: float, up_axis: str = "z"):
    return world_T_cam_from_pose(np.asarray(position, dtype=np.float64), elevation_deg,
                                 azimuth_deg, up_axis)
