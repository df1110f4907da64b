"""Proxy points of one trajectory: carving counts and occlusion-aware camera histories.

The volume is represented only by proxy points sampled uniformly in the scene
box when a trajectory starts (paper, appendix "Implementation details").
Every depth map updates, per proxy, its carving counts (n_in_view, n_behind;
workers.carving) and its camera history (a 7 x 14 direction histogram of the
cameras that plausibly saw it; models.camera_history). Normalised units.
"""

from __future__ import annotations

import numpy as np
import torch

from models.camera_history import empty_history, pack_history, update_history
from workers.carving import carved_occupancy, carving_update, view_points, visible_for_history


def sample_proxies(box_minimum: np.ndarray, box_maximum: np.ndarray, count: int,
                   rng: np.random.Generator) -> np.ndarray:
    """(count, 3) float64 points uniform in the box."""
    box_minimum = np.asarray(box_minimum, dtype=np.float64)
    box_maximum = np.asarray(box_maximum, dtype=np.float64)
    return box_minimum + rng.random((int(count), 3)) * (box_maximum - box_minimum)


class ProxyState:
    """points: (P, 3) float64; n_in_view, n_behind: (P,) int64; history: (P, E*A) bool tensor."""

    def __init__(self, points: np.ndarray, elevation_bins: int = 7, azimuth_bins: int = 14):
        self.points = np.asarray(points, dtype=np.float64)
        self.points_torch = torch.from_numpy(self.points.astype(np.float32))
        self.elevation_bins = elevation_bins
        self.azimuth_bins = azimuth_bins
        self.n_in_view = np.zeros(len(self.points), dtype=np.int64)
        self.n_behind = np.zeros(len(self.points), dtype=np.int64)
        self.history = empty_history(len(self.points), elevation_bins, azimuth_bins)

    @property
    def bins(self) -> int:
        return self.elevation_bins * self.azimuth_bins

    def integrate(self, depths: list[np.ndarray], world_T_cams: list[np.ndarray], K: np.ndarray,
                  sensor_range: float, carving_tolerance: float, history_tolerance: float) -> None:
        """Carve with, and record in the histories, each depth map (H, W) seen from its pose.

        Depth 0 (or beyond the sensor range) marks pixels that say nothing.
        """
        if not depths:
            return
        saw = []
        for depth, world_T_cam in zip(depths, world_T_cams):
            view = view_points(self.points, depth, world_T_cam, K, sensor_range)
            in_view, behind = carving_update(view, carving_tolerance)
            self.n_in_view += in_view
            self.n_behind += behind
            saw.append(visible_for_history(view, history_tolerance))
        centres = torch.from_numpy(np.stack([pose[:3, 3] for pose in world_T_cams]).astype(np.float32))
        self.history = update_history(self.history, self.points_torch, centres,
                                      torch.from_numpy(np.stack(saw)), self.elevation_bins,
                                      self.azimuth_bins)

    def pseudo_occupancy(self, threshold: float) -> tuple[np.ndarray, np.ndarray]:
        """(occupied, known), both (P,) bool: score-based carving of the counts so far."""
        return carved_occupancy(self.n_in_view, self.n_behind, threshold)

    def packed_history(self) -> np.ndarray:
        return pack_history(self.history)
