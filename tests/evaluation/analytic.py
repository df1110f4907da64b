"""Independent helpers for the evaluation tests: a ray-cast depth renderer
straight on trimesh (not the scenes room's renderer) and cube cameras."""

from __future__ import annotations

import numpy as np
import trimesh

from scenes.camera import intrinsics, pixel_rays, world_T_cam_from_pose


def depth_map(mesh: trimesh.Trimesh, world_T_cam: np.ndarray, K: np.ndarray, height: int,
              width: int) -> np.ndarray:
    """(H, W) float32 z-depth of the first hit, 0 where the ray misses."""
    rays = pixel_rays(height, width, K).reshape(-1, 3)
    directions = rays @ world_T_cam[:3, :3].T
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    origins = np.repeat(world_T_cam[None, :3, 3], len(unit), axis=0)
    locations, ray_index, _ = mesh.ray.intersects_location(origins, unit, multiple_hits=False)
    depth = np.zeros(len(unit))
    offsets = locations - world_T_cam[:3, 3]
    depth[ray_index] = offsets @ world_T_cam[:3, 2]
    return depth.reshape(height, width).astype(np.float32)


def cube_cameras(distance: float) -> list[np.ndarray]:
    """Six cameras on the axes at ``distance`` from the origin, each looking at it
    (the unit-free cube tests use a cube centred on the origin, up = z)."""
    poses = []
    for azimuth in (0, 90, 180, 270):
        forward = np.array([np.cos(np.deg2rad(azimuth)), np.sin(np.deg2rad(azimuth)), 0.0])
        poses.append(world_T_cam_from_pose(-distance * forward, 0.0, azimuth, "z"))
    for sign in (1.0, -1.0):
        # Straight up/down views are outside the convention's elevation range
        # (right = forward x up degenerates), so they are built by hand.
        position = np.array([0.0, 0.0, -sign * distance])
        forward = np.array([0.0, 0.0, sign])
        right = np.array([0.0, 1.0, 0.0])
        down = np.cross(forward, right)
        world_T_cam = np.eye(4)
        world_T_cam[:3, 0], world_T_cam[:3, 1], world_T_cam[:3, 2] = right, down, forward
        world_T_cam[:3, 3] = position
        poses.append(world_T_cam)
    return poses


def camera(height: int = 48, width: int = 64, fov_deg: float = 60.0):
    return intrinsics(height, width, fov_deg), height, width
