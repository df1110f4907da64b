"""Data that leaves the scenes room: boxes and rendered frames."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in world coordinates.

    minimum, maximum: (3,) float64, minimum < maximum on every axis.
    """

    minimum: np.ndarray
    maximum: np.ndarray

    def __post_init__(self):
        minimum = np.asarray(self.minimum, dtype=np.float64).reshape(3)
        maximum = np.asarray(self.maximum, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(minimum)) and np.all(np.isfinite(maximum))):
            raise ValueError(f"box corners must be finite, got {minimum} .. {maximum}")
        if np.any(maximum <= minimum):
            raise ValueError(f"box is empty or flat: {minimum} .. {maximum}")
        object.__setattr__(self, "minimum", minimum)
        object.__setattr__(self, "maximum", maximum)

    @property
    def extent(self) -> np.ndarray:
        return self.maximum - self.minimum

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.minimum + self.maximum)

    @property
    def diagonal(self) -> float:
        """Length of the box diagonal: the project's unit of length."""
        return float(np.linalg.norm(self.extent))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: which of the points (N, 3) lie inside the closed box."""
        points = np.asarray(points)
        return np.all((points >= self.minimum) & (points <= self.maximum), axis=-1)

    def scaled(self, factor: float) -> "Box":
        """The box scaled about its centre."""
        half = 0.5 * factor * self.extent
        return Box(self.centre - half, self.centre + half)


@dataclass(frozen=True)
class Frame:
    """One rendered camera frame.

    rgb: (H, W, 3) uint8.
    depth: (H, W) float32, z-depth along the optical axis; 0 where nothing is hit.
    mask: (H, W) bool, True where a ray hit geometry.
    world_T_cam: (4, 4) float64, the pose it was rendered from.
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    world_T_cam: np.ndarray
