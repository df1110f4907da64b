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
    extra slack of the depth test, in multiples of the local depth slope.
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


def depth_slope(depth_map: np.ndarray) -> np.ndarray:
    """(H, W) local depth change per pixel, |dz/du| + |dz/dv|.

    Per axis, where the depth is monotone through a pixel the smaller
    one-sided difference is its slope; where it is not (the pixel is a local
    extremum, e.g. a pole or ledge a pixel wide, or sits on an occlusion
    edge with the far side on both hands) the slope is 0, so thin occluders
    keep their full occluding power. A neighbour that missed all geometry
    or lies outside the image leaves the other side's difference.
    """
    depth = depth_map.astype(np.float64)
    hit = depth > 0

    def one_axis(axis: int) -> np.ndarray:
        forward = np.full(depth.shape, np.nan)
        backward = np.full(depth.shape, np.nan)
        difference = np.diff(depth, axis=axis)
        both = np.logical_and(np.take(hit, range(depth.shape[axis] - 1), axis=axis),
                              np.take(hit, range(1, depth.shape[axis]), axis=axis))
        difference[~both] = np.nan
        if axis == 0:
            forward[:-1], backward[1:] = difference, difference
        else:
            forward[:, :-1], backward[:, 1:] = difference, difference
        monotone = forward * backward > 0
        smaller = np.fmin(np.abs(forward), np.abs(backward))
        one_sided = np.isnan(forward) | np.isnan(backward)
        slope = np.where(monotone | one_sided, smaller, 0.0)
        return np.nan_to_num(slope, nan=0.0)

    return one_axis(0) + one_axis(1)


def silhouette_depth(depth_map: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N,) nearest hit depth among the four pixel centres around each image
    position uv (N, 2); inf where none of them hit."""
    height, width = depth_map.shape
    base_col = np.floor(uv[:, 0] - 0.5).astype(np.int64)
    base_row = np.floor(uv[:, 1] - 0.5).astype(np.int64)
    nearest = np.full(len(uv), np.inf)
    for d_row in (0, 1):
        for d_col in (0, 1):
            rows = np.clip(base_row + d_row, 0, height - 1)
            cols = np.clip(base_col + d_col, 0, width - 1)
            depth = depth_map[rows, cols].astype(np.float64)
            nearest = np.minimum(nearest, np.where(depth > 0, depth, np.inf))
    return nearest


def facing_camera(points: np.ndarray, outward: np.ndarray, world_T_cam: np.ndarray) -> np.ndarray:
    """(N,) bool: False where a point's outward normal points away from the camera
    (its own solid hides it); points with a zero normal (two-sided) face every camera."""
    return np.einsum("ij,ij->i", outward, world_T_cam[:3, 3] - points) >= 0


def visible_points(points: np.ndarray, depth_map: np.ndarray, world_T_cam: np.ndarray,
                   K: np.ndarray, lengths: CoverageLengths,
                   outward: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: which points (N, 3) a frame sees (visibility variant).

    depth_map: (H, W) z-depth, 0 where no geometry was hit; outward: (N, 3)
    outward normals or None. A point in the frustum and in range, facing the
    camera, is seen when its z-depth is at most the depth of the pixel it
    falls in plus a slack: the absolute tolerance plus ``pixel_slack`` times
    the local depth slope, since on a slanted surface the pixel centre
    measures a depth up to a pixel's worth of slope in front of the point.
    The facing test matters: the back face of a wall thinner than the
    tolerance, or a face seen edge-on (thinner than a pixel, so borrowing the
    depth of whatever lies behind its edge), would pass the depth test alone.
    """
    height, width = depth_map.shape
    inside, rows, cols, depth = in_view(points, world_T_cam, K, height, width,
                                        lengths.sensor_range)
    if outward is not None:
        inside &= facing_camera(points, outward, world_T_cam)
    surface = depth_map[rows[inside], cols[inside]].astype(np.float64)
    # A point whose pixel's centre ray missed all geometry lies on a
    # silhouette edge: the pixel centres around it that did hit decide.
    missed = surface <= 0
    if np.any(missed):
        uv, _ = project(points[inside][missed], world_T_cam, K)
        surface[missed] = silhouette_depth(depth_map, uv)
    hit = np.isfinite(surface) & (surface > 0)
    slope = depth_slope(depth_map)[rows[inside], cols[inside]]
    slack = lengths.depth_tolerance + lengths.pixel_slack * slope
    seen = hit & (depth[inside] <= surface + slack)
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
                  K: np.ndarray, lengths: CoverageLengths, variant: str,
                  outward: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: the points a single frame covers, with the selected variant
    (outward normals are used by the visibility variant only)."""
    if variant == "visibility":
        return visible_points(points, depth_map, world_T_cam, K, lengths, outward)
    if variant == "backprojection":
        return backprojection_points(points, depth_map, world_T_cam, K, lengths)
    raise ValueError(f"unknown coverage variant {variant!r}")


def coverage_curve(points: np.ndarray, depth_maps, world_T_cams, K: np.ndarray,
                   lengths: CoverageLengths, variant: str,
                   outward: np.ndarray | None = None) -> np.ndarray:
    """Covered fraction (T,) after each of T frames, for T depth maps and poses."""
    covered = np.zeros(len(points), dtype=bool)
    curve = []
    for depth_map, world_T_cam in zip(depth_maps, world_T_cams):
        covered |= seen_by_frame(points, depth_map, world_T_cam, K, lengths, variant, outward)
        curve.append(covered.mean())
    return np.asarray(curve)


class CoverageTracker:
    """Union of the points covered by the pose frames of one trajectory.

    points: (N, 3) ground-truth surface points; outward: (N, 3) their outward
    normals (zero: two-sided) or None; K: (3, 3) intrinsics of the frames
    given to ``add``/``gain``.
    """

    def __init__(self, points: np.ndarray, K: np.ndarray, lengths: CoverageLengths,
                 variant: str, outward: np.ndarray | None = None):
        if variant not in ("visibility", "backprojection"):
            raise ValueError(f"unknown coverage variant {variant!r}")
        self.points = np.asarray(points, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[1] != 3 or len(self.points) == 0:
            raise ValueError(f"points must be (N, 3) with N > 0, got {self.points.shape}")
        self.outward = None if outward is None else np.asarray(outward, dtype=np.float64)
        if self.outward is not None and self.outward.shape != self.points.shape:
            raise ValueError(f"outward normals {self.outward.shape} do not match points "
                             f"{self.points.shape}")
        self.K = K
        self.lengths = lengths
        self.variant = variant
        self.covered = np.zeros(len(self.points), dtype=bool)

    @property
    def coverage(self) -> float:
        return float(self.covered.mean())

    def _seen(self, depth_map: np.ndarray, world_T_cam: np.ndarray,
              subset: np.ndarray) -> np.ndarray:
        outward = None if self.outward is None else self.outward[subset]
        return seen_by_frame(self.points[subset], depth_map, world_T_cam, self.K,
                             self.lengths, self.variant, outward)

    def gain(self, depth_map: np.ndarray, world_T_cam: np.ndarray) -> int:
        """Number of points a frame would newly cover; the state is unchanged."""
        uncovered = np.flatnonzero(~self.covered)
        return int(np.count_nonzero(self._seen(depth_map, world_T_cam, uncovered)))

    def add(self, depth_map: np.ndarray, world_T_cam: np.ndarray) -> float:
        """Cover what a frame sees; returns the coverage after it."""
        uncovered = np.flatnonzero(~self.covered)
        self.covered[uncovered[self._seen(depth_map, world_T_cam, uncovered)]] = True
        return self.coverage
