"""The pseudo-GT surface coverage gain of a frame (paper, "Surface coverage gain module" and
appendix "Pseudo-GT surface coverage gain"): the frame's back-projected surface points that are
new, i.e. inside the scene box and farther than epsilon from every point of S_t, counted at one
point per epsilon-sized cube of the box so that the count is a uniform density on the surface,
whatever the viewing distance. The explorer counts it for the frames it captures
(workers.surface_cloud); replay counts it again for frames of other steps of the same trajectory
(learner.distant_cameras), against the S_t of the step it replays. Pure numpy / scipy; everything
in normalised units."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def voxel_keys(points: np.ndarray, origin: np.ndarray, size: float) -> np.ndarray:
    """(N,) int64 key of the cube of side `size` holding each point (21 bits per axis)."""
    ijk = np.floor((points - origin) / size).astype(np.int64) + (1 << 20)
    ijk = np.clip(ijk, 0, (1 << 21) - 1)
    return (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]


def in_box(points: np.ndarray, minimum: np.ndarray, maximum: np.ndarray) -> np.ndarray:
    return np.all((points >= minimum) & (points <= maximum), axis=-1)


def new_surface(points: np.ndarray, tree: cKDTree | None, minimum: np.ndarray, maximum: np.ndarray,
                epsilon: float) -> np.ndarray:
    """(M,) bool: the points (M, 3) inside the box and farther than epsilon from every point of
    the cloud in `tree` (None: an empty cloud)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    new = in_box(points, minimum, maximum)
    if tree is not None and tree.n and new.any():
        distance, _ = tree.query(points[new], k=1, distance_upper_bound=epsilon)
        new[np.flatnonzero(new)] = ~np.isfinite(distance)
    return new


def surface_gain(points: np.ndarray, tree: cKDTree | None, minimum: np.ndarray, maximum: np.ndarray,
                 epsilon: float) -> int:
    """Pseudo-GT coverage gain of a frame whose back-projected points are (M, 3), against the
    cloud S_t in `tree`: its new points counted at one per epsilon cube of the box."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    fresh = points[new_surface(points, tree, minimum, maximum, epsilon)]
    return int(np.unique(voxel_keys(fresh, np.asarray(minimum, dtype=np.float64), epsilon)).size)
