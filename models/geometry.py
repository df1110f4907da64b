"""Batched torch twins of ``scenes/camera.py`` (the project's one convention).

``world_T_cam`` (..., 4, 4) maps camera to world coordinates; OpenCV axes
(x right, y down, z forward); pixel ``(i, j)`` has its centre at
``(j + 0.5, i + 0.5)``, which is what ``grid_sample(align_corners=False)``
expects; depth is the camera z. Every function broadcasts over leading
batch dimensions and is differentiable.
"""

from __future__ import annotations

import math

import torch


def intrinsics(height: int, width: int, fov_deg: float = 60.0, batch_shape=(),
               dtype=torch.float32, device=None) -> torch.Tensor:
    """Pinhole K (*batch_shape, 3, 3), field of view on the short side."""
    if height <= 0 or width <= 0:
        raise ValueError(f"image size must be positive, got {height}x{width}")
    if not 0.0 < fov_deg < 180.0:
        raise ValueError(f"fov_deg must be in (0, 180), got {fov_deg}")
    focal = 0.5 * min(height, width) / math.tan(math.radians(fov_deg) / 2.0)
    K = torch.tensor([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]],
                     dtype=dtype, device=device)
    return K.expand(*batch_shape, 3, 3).clone()


def scale_intrinsics(K: torch.Tensor, scale_x: float, scale_y: float) -> torch.Tensor:
    """K for an image resized by (scale_x, scale_y); exact for corner-origin pixels."""
    scale = torch.tensor([scale_x, scale_y, 1.0], dtype=K.dtype, device=K.device)
    return K * scale[:, None]


def invert_rigid(a_T_b: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid transform(s) (..., 4, 4)."""
    rotation_t = a_T_b[..., :3, :3].transpose(-1, -2)
    translation = -(rotation_t @ a_T_b[..., :3, 3:4])
    bottom = torch.zeros_like(a_T_b[..., 3:4, :])
    bottom[..., 3] = 1.0
    return torch.cat([torch.cat([rotation_t, translation], dim=-1), bottom], dim=-2)


def transform_points(a_T_b: torch.Tensor, points_b: torch.Tensor) -> torch.Tensor:
    """Points (..., N, 3) from frame b to frame a with a_T_b (..., 4, 4)."""
    return points_b @ a_T_b[..., :3, :3].transpose(-1, -2) + a_T_b[..., None, :3, 3]


def project_camera(points_cam: torch.Tensor, K: torch.Tensor, eps: float = 1e-8):
    """Camera-frame points (..., N, 3) -> (uv (..., N, 2), depth (..., N)).

    uv of points with depth <= eps is meaningless (kept finite for autograd);
    callers mask with ``depth > eps``.
    """
    depth = points_cam[..., 2]
    safe = torch.where(depth.abs() > eps, depth, torch.full_like(depth, eps))
    xy = points_cam[..., :2] / safe[..., None]
    focal = torch.stack([K[..., 0, 0], K[..., 1, 1]], dim=-1)[..., None, :]
    centre = K[..., None, :2, 2]
    return xy * focal + centre, depth


def project(points_world: torch.Tensor, world_T_cam: torch.Tensor, K: torch.Tensor, eps=1e-8):
    """World points (..., N, 3) -> (uv (..., N, 2), depth (..., N)) in camera world_T_cam."""
    return project_camera(transform_points(invert_rigid(world_T_cam), points_world), K, eps)


def pixel_rays(height: int, width: int, K: torch.Tensor) -> torch.Tensor:
    """Camera-frame rays with z = 1 through pixel centres: (..., H, W, 3) for K (..., 3, 3)."""
    rows = torch.arange(height, dtype=K.dtype, device=K.device) + 0.5
    cols = torch.arange(width, dtype=K.dtype, device=K.device) + 0.5
    v, u = torch.meshgrid(rows, cols, indexing="ij")
    fx = K[..., 0, 0, None, None]
    fy = K[..., 1, 1, None, None]
    x = (u - K[..., 0, 2, None, None]) / fx
    y = (v - K[..., 1, 2, None, None]) / fy
    return torch.stack([x, y, torch.ones_like(x)], dim=-1)


def back_project(depth: torch.Tensor, world_T_cam: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Every pixel of z-depth maps (..., H, W) -> world points (..., H, W, 3)."""
    height, width = depth.shape[-2:]
    points_cam = pixel_rays(height, width, K) * depth[..., None]
    flat = points_cam.reshape(*points_cam.shape[:-3], height * width, 3)
    return transform_points(world_T_cam, flat).reshape(points_cam.shape)


def uv_to_grid(uv: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Continuous pixel coordinates -> grid_sample coordinates in [-1, 1] (align_corners=False)."""
    scale = torch.tensor([2.0 / width, 2.0 / height], dtype=uv.dtype, device=uv.device)
    return uv * scale - 1.0


def sampling_grid(depth: torch.Tensor, target_world_T_cam: torch.Tensor,
                  source_world_T_cam: torch.Tensor, K_target: torch.Tensor,
                  K_source: torch.Tensor | None = None):
    """Where the target pixels land in a source image, given target depth: ``(grid (..., H, W,
    2) for grid_sample, z (..., H, W) their depth in the source camera)``. Arguments as warp_grid."""
    height, width = depth.shape[-2:]
    K_source = K_target if K_source is None else K_source
    source_T_target = invert_rigid(source_world_T_cam) @ target_world_T_cam
    points_target = pixel_rays(height, width, K_target) * depth[..., None]
    flat = points_target.reshape(*points_target.shape[:-3], height * width, 3)
    uv, z = project_camera(transform_points(source_T_target, flat), K_source)
    return uv_to_grid(uv, height, width).reshape(*depth.shape, 2), z.reshape(depth.shape)


def warp_grid(depth: torch.Tensor, target_world_T_cam: torch.Tensor,
              source_world_T_cam: torch.Tensor, K_target: torch.Tensor,
              K_source: torch.Tensor | None = None):
    """Where the target pixels land in a source image, given target depth.

    depth: (..., H, W) target z-depth; poses (..., 4, 4); K (..., 3, 3).
    Returns ``(grid (..., H, W, 2) for grid_sample, valid (..., H, W) bool)``
    where valid means in front of the source camera and inside its image.
    """
    grid, z = sampling_grid(depth, target_world_T_cam, source_world_T_cam, K_target, K_source)
    valid = (z > 1e-6) & (grid.abs() <= 1.0).all(dim=-1)
    return grid, valid


def plane_sweep_grids(plane_depths: torch.Tensor, target_world_T_cam: torch.Tensor,
                      source_world_T_cam: torch.Tensor, K: torch.Tensor,
                      height: int, width: int):
    """Sampling grids of m sources for D fronto-parallel planes of the target.

    plane_depths: (D,); target_world_T_cam (B, 4, 4); source_world_T_cam
    (B, m, 4, 4); K (B, 3, 3) at the (height, width) feature resolution.
    Returns ``(grid (B, m, D, H, W, 2), valid (B, m, D, H, W) bool)``.
    """
    batch, sources = source_world_T_cam.shape[:2]
    planes = plane_depths.shape[0]
    depth = plane_depths.to(K.dtype).view(1, 1, planes, 1, 1).expand(batch, sources, planes,
                                                                      height, width)
    return warp_grid(depth, target_world_T_cam[:, None, None],
                     source_world_T_cam[:, :, None], K[:, None, None])
