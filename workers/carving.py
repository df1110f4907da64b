"""Score-based space carving of proxy points against depth maps (pure functions).

A point is occupied iff it lies behind the surface of (almost) every depth map
that sees it (paper, appendix "Pseudo-GT volume occupancy"): we count, per
proxy point, the depth maps that have it in view (n_in_view) and those for
which it is behind the depth surface, allowing it to sit up to a carving
tolerance in front of that surface (n_behind). Its score n_behind / n_in_view
is compared with a threshold (0.95 in the paper), so a few wrong depth maps do
not carve away real matter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.camera import project


@dataclass(frozen=True)
class DepthView:
    """What carving needs from one frame.

    in_view: (P,) bool, the point projects inside the image, in front of the camera,
        onto a pixel with a usable depth, and no farther than the sensor range.
    point_depth: (P,) float, z-depth of each point in this camera.
    surface_depth: (P,) float, the depth map's value at the pixel of each point
        (NaN where not in view).
    """

    in_view: np.ndarray
    point_depth: np.ndarray
    surface_depth: np.ndarray


def view_points(points_world: np.ndarray, depth: np.ndarray, world_T_cam: np.ndarray,
                K: np.ndarray, sensor_range: float) -> DepthView:
    """Look up each point (P, 3) in a z-depth map (H, W) seen from world_T_cam.

    Pixels whose depth is not positive and finite, or beyond the sensor range, say
    nothing about the space behind them: a depth network that sees sky predicts
    some far depth, and trusting it would carve the sky into matter.
    """
    height, width = depth.shape
    uv, z = project(points_world, world_T_cam, K)
    in_front = z > 1e-9
    u = np.where(in_front, uv[:, 0], -1.0)
    v = np.where(in_front, uv[:, 1], -1.0)
    inside = in_front & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    cols = np.clip(np.floor(u).astype(np.int64), 0, width - 1)
    rows = np.clip(np.floor(v).astype(np.int64), 0, height - 1)
    surface = np.where(inside, depth[rows, cols], np.nan)
    usable = inside & np.isfinite(surface) & (surface > 0) & (surface <= sensor_range) & (z <= sensor_range)
    return DepthView(in_view=usable, point_depth=z, surface_depth=np.where(usable, surface, np.nan))


def carving_update(view: DepthView, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Increments (in_view, behind) as (P,) int arrays for one depth map.

    behind: in view and no more than `tolerance` in front of the depth surface.
    """
    if tolerance < 0:
        raise ValueError(f"carving tolerance must be >= 0, got {tolerance}")
    behind = view.in_view & (view.point_depth >= view.surface_depth - tolerance)
    return view.in_view.astype(np.int64), behind.astype(np.int64)


def carved_occupancy(n_in_view: np.ndarray, n_behind: np.ndarray, threshold: float):
    """Pseudo-ground-truth occupancy from carving counts.

    Returns (occupied (P,) bool, known (P,) bool): a point never seen by a depth map is
    not known, and must not be supervised.
    """
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"carving threshold must lie in (0, 1], got {threshold}")
    n_in_view = np.asarray(n_in_view)
    n_behind = np.asarray(n_behind)
    known = n_in_view > 0
    score = np.divide(n_behind, n_in_view, out=np.zeros(n_in_view.shape, dtype=np.float64),
                      where=known)
    return known & (score >= threshold), known


def visible_for_history(view: DepthView, tolerance: float) -> np.ndarray:
    """(P,) bool: cameras to record in a point's history (occlusion-aware).

    Only cameras that had the point in view and for which it was not farther than
    `tolerance` behind the depth surface: the point was plausibly visible, whether
    empty or occupied (appendix, "Occlusion-aware camera history features").
    """
    return view.in_view & (view.point_depth <= view.surface_depth + tolerance)
