"""The project's one camera convention, in numpy.

Every room uses these definitions (``models/geometry.py`` holds the batched
torch twins and is tested against this module):

* Poses are ``world_T_cam``: a 4x4 matrix that maps homogeneous camera
  coordinates to world coordinates (its last column is the camera centre).
* Camera axes follow OpenCV: x right, y down, z forward (the optical axis).
* Pixel ``(row i, col j)`` covers ``[j, j+1) x [i, i+1)`` in continuous image
  coordinates ``(u, v)``; its centre is ``(j + 0.5, i + 0.5)``. This matches
  ``torch.nn.functional.grid_sample(..., align_corners=False)``.
* Intrinsics: square pixels, the field of view (60 degrees by default) spans
  the short side of the image, principal point at the image centre.
* Depth is measured along the optical axis (camera z), not along the ray.
* Orientation on the pose grid is (elevation, azimuth) in degrees about the
  scene's up axis (``"x"``, ``"y"`` or ``"z"``, positive direction). Azimuth 0
  looks along the first horizontal axis ``e1`` and azimuth 90 along ``e2``,
  where ``(e1, e2, up)`` is right-handed: up=z -> (x, y), up=y -> (z, x),
  up=x -> (y, z). Positive elevation looks up.
"""

from __future__ import annotations

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}


def up_vector(up_axis: str) -> np.ndarray:
    """Unit vector of the scene's up axis (3,)."""
    if up_axis not in AXES:
        raise ValueError(f"up_axis must be one of 'x', 'y', 'z', got {up_axis!r}")
    vector = np.zeros(3)
    vector[AXES[up_axis]] = 1.0
    return vector


def horizontal_axes(up_axis: str) -> tuple[np.ndarray, np.ndarray]:
    """The two horizontal unit vectors (e1, e2) with (e1, e2, up) right-handed."""
    up_index = AXES[up_axis] if up_axis in AXES else None
    if up_index is None:
        raise ValueError(f"up_axis must be one of 'x', 'y', 'z', got {up_axis!r}")
    e1 = np.zeros(3)
    e2 = np.zeros(3)
    e1[(up_index + 1) % 3] = 1.0
    e2[(up_index + 2) % 3] = 1.0
    return e1, e2


def intrinsics(height: int, width: int, fov_deg: float = 60.0) -> np.ndarray:
    """Pinhole matrix K (3, 3) with the field of view on the short side."""
    if height <= 0 or width <= 0:
        raise ValueError(f"image size must be positive, got {height}x{width}")
    if not 0.0 < fov_deg < 180.0:
        raise ValueError(f"fov_deg must be in (0, 180), got {fov_deg}")
    focal = 0.5 * min(height, width) / np.tan(np.deg2rad(fov_deg) / 2.0)
    return np.array(
        [[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]]
    )


def forward_vector(elevation_deg, azimuth_deg, up_axis: str) -> np.ndarray:
    """Viewing direction(s) for elevation/azimuth in degrees: (..., 3)."""
    elevation = np.deg2rad(np.asarray(elevation_deg, dtype=np.float64))
    azimuth = np.deg2rad(np.asarray(azimuth_deg, dtype=np.float64))
    e1, e2 = horizontal_axes(up_axis)
    up = up_vector(up_axis)
    horizontal = np.cos(azimuth)[..., None] * e1 + np.sin(azimuth)[..., None] * e2
    return np.cos(elevation)[..., None] * horizontal + np.sin(elevation)[..., None] * up


def world_T_cam_from_pose(position, elevation_deg, azimuth_deg, up_axis: str) -> np.ndarray:
    """world_T_cam (..., 4, 4) for camera centre(s) and orientation(s).

    |elevation| must stay below 90 degrees: the camera's right axis is the
    horizontal ``forward x up``, undefined when looking straight up or down.
    """
    position = np.asarray(position, dtype=np.float64)
    elevation = np.asarray(elevation_deg, dtype=np.float64)
    if np.any(np.abs(elevation) >= 90.0):
        raise ValueError("elevation must lie strictly between -90 and 90 degrees")
    forward = forward_vector(elevation, azimuth_deg, up_axis)
    up = up_vector(up_axis)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    down = np.cross(forward, right)
    shape = np.broadcast_shapes(position.shape[:-1], forward.shape[:-1])
    world_T_cam = np.zeros(shape + (4, 4))
    world_T_cam[..., :3, 0] = right
    world_T_cam[..., :3, 1] = down
    world_T_cam[..., :3, 2] = forward
    world_T_cam[..., :3, 3] = position
    world_T_cam[..., 3, 3] = 1.0
    return world_T_cam


def invert_rigid(a_T_b: np.ndarray) -> np.ndarray:
    """Inverse of rigid transform(s) (..., 4, 4) without a general inverse."""
    rotation = a_T_b[..., :3, :3]
    translation = a_T_b[..., :3, 3]
    b_T_a = np.zeros_like(a_T_b)
    b_T_a[..., :3, :3] = np.swapaxes(rotation, -1, -2)
    b_T_a[..., :3, 3] = -np.einsum("...ji,...j->...i", rotation, translation)
    b_T_a[..., 3, 3] = 1.0
    return b_T_a


def project(points_world: np.ndarray, world_T_cam: np.ndarray, K: np.ndarray):
    """Project world points (N, 3) into one camera.

    Returns ``(uv (N, 2), depth (N,))`` with continuous pixel coordinates and
    the z-depth; points with depth <= 0 get non-finite uv.
    """
    cam_T_world = invert_rigid(world_T_cam)
    points_cam = points_world @ cam_T_world[:3, :3].T + cam_T_world[:3, 3]
    depth = points_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (points_cam[:, :2] / depth[:, None]) * np.diag(K)[:2] + K[:2, 2]
    uv[depth <= 0] = np.nan
    return uv, depth


def pixel_rays(height: int, width: int, K: np.ndarray) -> np.ndarray:
    """Camera-frame ray directions through pixel centres, (H, W, 3), with z = 1."""
    cols, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    x = (cols - K[0, 2]) / K[0, 0]
    y = (rows - K[1, 2]) / K[1, 1]
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def back_project(depth: np.ndarray, world_T_cam: np.ndarray, K: np.ndarray,
                 mask: np.ndarray | None = None) -> np.ndarray:
    """World points (M, 3) of the pixels of a z-depth map (H, W) where mask holds.

    Without a mask every pixel with a positive finite depth is used.
    """
    height, width = depth.shape
    if mask is None:
        mask = np.isfinite(depth) & (depth > 0)
    rays = pixel_rays(height, width, K)[mask]
    points_cam = rays * depth[mask][:, None]
    return points_cam @ world_T_cam[:3, :3].T + world_T_cam[:3, 3]
