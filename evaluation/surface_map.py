"""The map a learned planner rebuilds, S_t, as an observer holds it: every point in arrival order,
with the colour of the pixel it was back-projected from.

S_t itself (workers/surface_cloud.py) keeps positions only. The observer is shown what the planner
perceived (workers.reconstruction.Perceived: the frame's RGB, its normalised pose and the points
its depth put into S_t), in the order S_t adds them, so it rebuilds the same rows. A point is the
back-projection of a pixel centre (models/depth_points.py), so projecting it into its own frame
lands on that centre (+0.5) and the floor of the projection is its pixel: its colour is read
there when it is added. Nothing flows back into the trajectory.
"""

from __future__ import annotations

import numpy as np

from scenes.camera import project


def pixel_colours(points: np.ndarray, world_T_cam: np.ndarray, K: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """(M, 3) uint8 colour of the pixel of `rgb` (H, W, 3) each point (M, 3) projects into through
    the camera world_T_cam (4, 4) with intrinsics K (points and pose in the same units); a point
    projecting off the image (float rounding at the border) takes the nearest pixel."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    height, width = rgb.shape[:2]
    if len(points) == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    uv, _ = project(points, np.asarray(world_T_cam, dtype=np.float64), np.asarray(K, dtype=np.float64))
    uv = np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0)
    cols = np.clip(np.floor(uv[:, 0]).astype(np.int64), 0, width - 1)
    rows = np.clip(np.floor(uv[:, 1]).astype(np.int64), 0, height - 1)
    return np.asarray(rgb, dtype=np.uint8)[rows, cols, :3]


def _z_depth(points: np.ndarray, world_T_cam: np.ndarray) -> np.ndarray:
    """(M,) float32 z-depth of points (M, 3) in the camera world_T_cam (4, 4), same units."""
    pose = np.asarray(world_T_cam, dtype=np.float64)
    return ((np.asarray(points, dtype=np.float64) - pose[:3, 3]) @ pose[:3, 2]).astype(np.float32)


class SurfaceMap:
    """One trajectory's S_t, rebuilt from what the planner perceived.

    scale: the scene box diagonal (perceived points and poses are divided by it); K: (3, 3) the
    frames' intrinsics; capacity: the rows S_t may hold (workers/surface_cloud.py keeps the first
    `capacity` points and drops the rest; None: no limit).

    points (count, 3) float32 normalised, colours (count, 3) uint8, frame (count,) int32: the
    number of the perceived frame each row came from, counted from 0 in the order shown; depth
    (count,) float32: each row's z-depth in that frame, normalised.
    """

    def __init__(self, scale: float, K: np.ndarray, capacity: int | None = None):
        self.scale = float(scale)
        self.K = np.asarray(K, dtype=np.float64)
        self.capacity = None if capacity is None else int(capacity)
        self._points: list[np.ndarray] = []
        self._colours: list[np.ndarray] = []
        self._frames: list[np.ndarray] = []
        self._depths: list[np.ndarray] = []
        self.count = 0
        self.frames_seen = 0

    def add(self, perceived) -> None:
        """The perceived frames (workers.reconstruction.Perceived) S_t integrates next, in order."""
        for item in perceived:
            points = np.asarray(item.points, dtype=np.float32).reshape(-1, 3)
            if self.capacity is not None:
                points = points[:max(0, self.capacity - self.count)]
            if len(points):
                self._points.append(points)
                self._colours.append(pixel_colours(points, item.world_T_cam, self.K, item.rgb))
                self._frames.append(np.full(len(points), self.frames_seen, dtype=np.int32))
                self._depths.append(_z_depth(points, item.world_T_cam))
                self.count += len(points)
            self.frames_seen += 1

    def _joined(self, parts: list, shape: tuple, dtype) -> np.ndarray:
        if len(parts) > 1:
            parts[:] = [np.concatenate(parts)]
        return parts[0] if parts else np.zeros(shape, dtype=dtype)

    @property
    def points(self) -> np.ndarray:
        """(count, 3) float32 normalised positions, in S_t's row order."""
        return self._joined(self._points, (0, 3), np.float32)

    @property
    def colours(self) -> np.ndarray:
        """(count, 3) uint8 colours of the rows."""
        return self._joined(self._colours, (0, 3), np.uint8)

    @property
    def depth(self) -> np.ndarray:
        """(count,) float32 z-depth of each row in its frame, normalised."""
        return self._joined(self._depths, (0,), np.float32)

    @property
    def frame(self) -> np.ndarray:
        """(count,) int32 perceived frame of each row."""
        return self._joined(self._frames, (0,), np.int32)

    def world_points(self) -> np.ndarray:
        """(count, 3) float64 positions in world units."""
        return self.points.astype(np.float64) * self.scale
