"""Voxel occupancy grid (unknown / free / occupied) over a scene box.

Used by the volumetric information-gain baseline: ground-truth depth maps are
cast into the grid, and a candidate camera is scored by the number of
distinct unknown voxels its rays cross before the first occupied voxel.
Rays are traversed by dense sampling at half a voxel (vectorised over all
rays of an image at once), which visits every voxel a ray crosses except
corner clips thinner than half a voxel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.camera import pixel_rays
from scenes.types import Box

UNKNOWN = np.uint8(0)
FREE = np.uint8(1)
OCCUPIED = np.uint8(2)


@dataclass(frozen=True)
class GridSpec:
    """Geometry of a cubic-voxel grid.

    origin: (3,) world position of the grid's minimum corner; voxel: edge
    length; shape: cells per world axis (x, y, z).
    """

    origin: np.ndarray
    voxel: float
    shape: tuple[int, int, int]

    @staticmethod
    def over_box(box: Box, cells_on_longest_side: int) -> "GridSpec":
        voxel = float(box.extent.max()) / cells_on_longest_side
        shape = tuple(int(n) for n in np.maximum(np.ceil(box.extent / voxel - 1e-9), 1))
        return GridSpec(origin=box.minimum.copy(), voxel=voxel, shape=shape)

    @property
    def maximum(self) -> np.ndarray:
        return self.origin + self.voxel * np.asarray(self.shape)

    def linear_index(self, points: np.ndarray) -> np.ndarray:
        """Flat voxel index (N,) of points (N, 3); -1 outside the grid."""
        cells = np.floor((points - self.origin) / self.voxel).astype(np.int64)
        shape = np.asarray(self.shape)
        inside = np.all((cells >= 0) & (cells < shape), axis=-1)
        safe = np.where(inside[:, None], cells, 0)
        flat = np.ravel_multi_index(tuple(safe.T), self.shape)
        return np.where(inside, flat, -1)


def camera_rays(world_T_cam: np.ndarray, K: np.ndarray, height: int, width: int,
                stride: int):
    """Origins (3,), world directions (R, 3) with camera-z component 1, and the
    (rows, cols) pixel indices of every stride-th pixel (centred in its block)."""
    rays = pixel_rays(height, width, K)
    rows = np.arange(stride // 2, height, stride)
    cols = np.arange(stride // 2, width, stride)
    picked = rays[rows[:, None], cols[None, :]].reshape(-1, 3)
    directions = picked @ world_T_cam[:3, :3].T
    grid_rows, grid_cols = np.meshgrid(rows, cols, indexing="ij")
    return world_T_cam[:3, 3], directions, grid_rows.ravel(), grid_cols.ravel()


def box_entry_exit(origin: np.ndarray, directions: np.ndarray, minimum: np.ndarray,
                   maximum: np.ndarray):
    """Ray parameters (R,), (R,) where rays origin + t d enter and leave a box
    (slab method; t_exit < t_enter when a ray misses it)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / directions
        t1 = (minimum - origin) * inverse
        t2 = (maximum - origin) * inverse
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.maximum(t_near, 0.0), t_far


def sample_segments(origin: np.ndarray, directions: np.ndarray, t_start: np.ndarray,
                    t_end: np.ndarray, spacing: float):
    """Points along each ray from t_start to t_end, every ``spacing`` world units.

    Returns ``(points (R, S, 3), valid (R, S) bool)``; S is the longest ray's count.
    """
    speed = np.linalg.norm(directions, axis=1)
    dt = spacing / speed
    counts = np.where(t_end > t_start, np.ceil((t_end - t_start) / dt), 0).astype(np.int64)
    n_samples = int(counts.max()) if len(counts) else 0
    steps = np.arange(max(n_samples, 1))
    # Mid-interval samples, the last clipped so no sample passes t_end.
    t = np.minimum(t_start[:, None] + (steps[None, :] + 0.5) * dt[:, None], t_end[:, None])
    valid = steps[None, :] < counts[:, None]
    points = origin + t[..., None] * directions[:, None, :]
    return points, valid


def integrate_depth(states: np.ndarray, spec: GridSpec, depth: np.ndarray,
                    world_T_cam: np.ndarray, K: np.ndarray, sensor_range: float,
                    stride: int) -> np.ndarray:
    """New flat state array (nx*ny*nz,) after casting one ground-truth depth map.

    Voxels crossed before a ray's hit become free (occupied ones stay
    occupied: the depth is perfect, a graze is a sampling artefact); the voxel
    of a hit within sensor range becomes occupied; a ray without a hit, or
    hitting beyond the range, frees the voxels up to the range.
    """
    height, width = depth.shape
    origin, directions, rows, cols = camera_rays(world_T_cam, K, height, width, stride)
    hit_depth = depth[rows, cols].astype(np.float64)
    hit = (hit_depth > 0) & (hit_depth <= sensor_range)
    free_until = np.where(hit, hit_depth, sensor_range)
    t_enter, t_exit = box_entry_exit(origin, directions, spec.origin, spec.maximum)
    # Stop half a voxel short of the surface so the free samples do not
    # spill into the hit voxel.
    speed = np.linalg.norm(directions, axis=1)
    t_stop = np.minimum(t_exit, free_until - np.where(hit, 0.5 * spec.voxel / speed, 0.0))
    points, valid = sample_segments(origin, directions, t_enter, t_stop, 0.5 * spec.voxel)
    new_states = states.copy()
    free_voxels = spec.linear_index(points[valid])
    free_voxels = free_voxels[free_voxels >= 0]
    new_states[free_voxels] = np.where(new_states[free_voxels] == OCCUPIED, OCCUPIED, FREE)
    surface = origin + hit_depth[hit, None] * directions[hit]
    occupied = spec.linear_index(surface)
    new_states[occupied[occupied >= 0]] = OCCUPIED
    return new_states


def unknown_seen(states: np.ndarray, spec: GridSpec, world_T_cam: np.ndarray, K: np.ndarray,
                 height: int, width: int, sensor_range: float, stride: int) -> int:
    """Distinct unknown voxels crossed by a camera's rays before the first
    occupied voxel, within sensor range (the information gain of a view)."""
    origin, directions, _, _ = camera_rays(world_T_cam, K, height, width, stride)
    t_enter, t_exit = box_entry_exit(origin, directions, spec.origin, spec.maximum)
    t_end = np.minimum(t_exit, sensor_range)
    points, valid = sample_segments(origin, directions, t_enter, t_end, 0.5 * spec.voxel)
    flat = np.full(valid.shape, -1, dtype=np.int64)
    flat[valid] = spec.linear_index(points[valid])
    sample_state = np.where(flat >= 0, states[np.maximum(flat, 0)], FREE)
    blocked = np.cumsum(sample_state == OCCUPIED, axis=1) > 0
    counted = (flat >= 0) & ~blocked & (sample_state == UNKNOWN)
    return int(len(np.unique(flat[counted])))


class OccupancyGrid:
    """Mutable wrapper holding one trajectory's voxel states (flat, uint8)."""

    def __init__(self, box: Box, cells_on_longest_side: int):
        self.spec = GridSpec.over_box(box, cells_on_longest_side)
        self.states = np.zeros(int(np.prod(self.spec.shape)), dtype=np.uint8)

    def integrate(self, depth: np.ndarray, world_T_cam: np.ndarray, K: np.ndarray,
                  sensor_range: float, stride: int) -> None:
        self.states = integrate_depth(self.states, self.spec, depth, world_T_cam, K,
                                      sensor_range, stride)

    def score(self, world_T_cam: np.ndarray, K: np.ndarray, height: int, width: int,
              sensor_range: float, stride: int) -> int:
        return unknown_seen(self.states, self.spec, world_T_cam, K, height, width,
                            sensor_range, stride)

    def counts(self) -> dict[str, int]:
        return {name: int(np.count_nonzero(self.states == value))
                for name, value in (("unknown", UNKNOWN), ("free", FREE),
                                    ("occupied", OCCUPIED))}
