"""Ground-truth surface coverage of a set of pose frames.

Two variants, selected by CoverageConfig.variant:

* ``visibility`` (default): a ground-truth point is seen by a frame when it
  projects inside the image, lies in front of the camera within sensor range,
  and is not occluded: its z-depth is at most the frame's ground-truth depth
  at that pixel plus a tolerance.
* ``backprojection`` (the authors' protocol, REFERENCE.md): the frame's
  ground-truth depth is back-projected; a ground-truth point is seen when a
  back-projected point lies within ``cover_distance`` of it.

Both are pure functions of (points, depth map, pose, intrinsics, lengths);
CoverageTracker only accumulates the union over frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from evaluation.config import CoverageConfig
from scenes.camera import back_project, project


@dataclass(frozen=True)
class CoverageLengths:
    """Absolute lengths (world units) derived from a scene box diagonal.

    sensor_range: maximal z-depth seen; depth_tolerance: slack of the depth
    test; cover_distance: radius of the backprojection variant; pixel_slack:
    extra slack of the depth test, in pixel footprints at the point's depth.
    """

    sensor_range: float
    depth_tolerance: float
    cover_distance: float
    pixel_slack: float

    @staticmethod
    def from_config(config: CoverageConfig, box_diagonal: float) -> "CoverageLengths":
        return CoverageLengths(
            sensor_range=config.sensor_range * box_diagonal,
            depth_tolerance=config.depth_tolerance * box_diagonal,
            cover_distance=config.cover_distance * box_diagonal,
            pixel_slack=config.pixel_slack,
        )


def in_view(points: np.ndarray, world_T_cam: np.ndarray, K: np.ndarray, height: int,
            width: int, sensor_range: float):
    """Frustum and range test.

    Returns ``(inside (N,) bool, rows (N,) int, cols (N,) int, depth (N,))``;
    rows/cols are the pixel each point falls in (meaningful where inside).
    """
    uv, depth = project(points, world_T_cam, K)
    with np.errstate(invalid="ignore"):
        inside = ((depth > 0) & (depth <= sensor_range)
                  & (uv[:, 0] >= 0) & (uv[:, 0] < width)
                  & (uv[:, 1] >= 0) & (uv[:, 1] < height))
    cols = np.zeros(len(points), dtype=np.int64)
    rows = np.zeros(len(points), dtype=np.int64)
    cols[inside] = np.floor(uv[inside, 0]).astype(np.int64)
    rows[inside] = np.floor(uv[inside, 1]).astype(np.int64)
    return inside, rows, cols, depth


def visible_points(points: np.ndarray, depth_map: np.ndarray, world_T_cam: np.ndarray,
                   K: np.ndarray, lengths: CoverageLengths) -> np.ndarray:
    """(N,) bool: which points (N, 3) a frame sees (visibility variant).

    depth_map: (H, W) z-depth, 0 where no geometry was hit.
    """
    height, width = depth_map.shape
    inside, rows, cols, depth = in_view(points, world_T_cam, K, height, width,
                                        lengths.sensor_range)
    surface = depth_map[rows[inside], cols[inside]].astype(np.float64)
    # A point that projects onto a pixel whose centre ray missed all geometry
    # lies on a silhouette edge; it counts only when the pixel saw something.
    footprint = depth[inside] / K[0, 0]
    slack = lengths.depth_tolerance + lengths.pixel_slack * footprint
    seen = (surface > 0) & (depth[inside] <= surface + slack)
    visible = np.zeros(len(points), dtype=bool)
    visible[np.flatnonzero(inside)[seen]] = True
    return visible


def backprojected_cloud(depth_map: np.ndarray, world_T_cam: np.ndarray, K: np.ndarray,
                        sensor_range: float) -> np.ndarray:
    """World points (M, 3) of the pixels hit within sensor range."""
    mask = np.isfinite(depth_map) & (depth_map > 0) & (depth_map <= sensor_range)
    return back_project(depth_map.astype(np.float64), world_T_cam, K, mask)


def near_cloud(points: np.ndarray, cloud: np.ndarray, distance: float) -> np.ndarray:
    """(N,) bool: which points lie within distance of some cloud point (M, 3)."""
    if len(cloud) == 0 or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    nearest, _ = cKDTree(cloud).query(points, k=1, distance_upper_bound=distance)
    return np.isfinite(nearest)


def backprojection_points(points: np.ndarray, depth_map: np.ndarray,
                          world_T_cam: np.ndarray, K: np.ndarray,
                          lengths: CoverageLengths) -> np.ndarray:
    """(N,) bool: which points a frame covers (the authors' variant)."""
    cloud = backprojected_cloud(depth_map, world_T_cam, K, lengths.sensor_range)
    near = np.zeros(len(points), dtype=bool)
    if len(cloud) == 0:
        return near
    # Only points inside the cloud's bounds grown by cover_distance can be
    # near it (exact prefilter); it keeps the KD-tree queries small.
    reach = lengths.cover_distance
    candidate = np.all((points >= cloud.min(axis=0) - reach)
                       & (points <= cloud.max(axis=0) + reach), axis=1)
    near[candidate] = near_cloud(points[candidate], cloud, reach)
    return near


def seen_by_frame(points: np.ndarray, depth_map: np.ndarray, world_T_cam: np.ndarray,
                  K: np.ndarray, lengths: CoverageLengths, variant: str) -> np.ndarray:
    """(N,) bool: the points a single frame covers, with the selected variant."""
    if variant == "visibility":
        return visible_points(points, depth_map, world_T_cam, K, lengths)
    if variant == "backprojection":
        return backprojection_points(points, depth_map, world_T_cam, K, lengths)
    raise ValueError(f"unknown coverage variant {variant!r}")


def coverage_curve(points: np.ndarray, depth_maps, world_T_cams, K: np.ndarray,
                   lengths: CoverageLengths, variant: str) -> np.ndarray:
    """Covered fraction (T,) after each of T frames, for T depth maps and poses."""
    covered = np.zeros(len(points), dtype=bool)
    curve = []
    for depth_map, world_T_cam in zip(depth_maps, world_T_cams):
        covered |= seen_by_frame(points, depth_map, world_T_cam, K, lengths, variant)
        curve.append(covered.mean())
    return np.asarray(curve)


class CoverageTracker:
    """Union of the points covered by the pose frames of one trajectory.

    points: (N, 3) ground-truth surface points; K: (3, 3) intrinsics of the
    frames given to ``add``/``gain``.
    """

    def __init__(self, points: np.ndarray, K: np.ndarray, lengths: CoverageLengths,
                 variant: str):
        if variant not in ("visibility", "backprojection"):
            raise ValueError(f"unknown coverage variant {variant!r}")
        self.points = np.asarray(points, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[1] != 3 or len(self.points) == 0:
            raise ValueError(f"points must be (N, 3) with N > 0, got {self.points.shape}")
        self.K = K
        self.lengths = lengths
        self.variant = variant
        self.covered = np.zeros(len(self.points), dtype=bool)

    @property
    def coverage(self) -> float:
        return float(self.covered.mean())

    def _seen(self, depth_map: np.ndarray, world_T_cam: np.ndarray,
              subset: np.ndarray) -> np.ndarray:
        return seen_by_frame(self.points[subset], depth_map, world_T_cam, self.K,
                             self.lengths, self.variant)

    def gain(self, depth_map: np.ndarray, world_T_cam: np.ndarray) -> int:
        """Number of points a frame would newly cover; the state is unchanged."""
        uncovered = np.flatnonzero(~self.covered)
        return int(np.count_nonzero(self._seen(depth_map, world_T_cam, uncovered)))

    def add(self, depth_map: np.ndarray, world_T_cam: np.ndarray) -> float:
        """Cover what a frame sees; returns the coverage after it."""
        uncovered = np.flatnonzero(~self.covered)
        self.covered[uncovered[self._seen(depth_map, world_T_cam, uncovered)]] = True
        return self.coverage
