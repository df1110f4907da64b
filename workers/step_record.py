"""How the explorer lays out what it records (the record itself and the memory schema are the
contract in macarons_contracts/step_record.py): S_t's rows stored in Z-order per step, and the
proxies a step's coverage replay can draw.
"""

from __future__ import annotations

import numpy as np


def morton_codes(points: np.ndarray, minimum: np.ndarray, maximum: np.ndarray, bits: int = 10) -> np.ndarray:
    """(N,) uint64 Z-order codes of points (N, 3) on a 2^bits grid over the box (clipped)."""
    cells = (1 << bits) - 1
    grid = np.clip((np.asarray(points, np.float64) - minimum) / np.maximum(maximum - minimum, 1e-12) * cells,
                   0, cells).astype(np.uint64)
    code = np.zeros(len(grid), dtype=np.uint64)
    for bit in range(bits):
        for axis in range(3):
            code |= ((grid[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return code


class StoredSurfaceOrder:
    """Where the memory stores each row of S_t: every step's new rows in Z-order of their
    points, so that neighbours on the surface sit next to each other (the depth network's
    points arrive in the random order sample_surface_points draws them, which leaves the
    float32 cloud nearly incompressible: 1.1x against 1.4x in Z-order, bit-delta coded).
    filtered_row names stored rows, so S'_t = surface_xyz[filtered_row] is the explorer's
    S'_t, point for point and in its order; only S_t's own row order differs."""

    def __init__(self, box_minimum: np.ndarray, box_maximum: np.ndarray, capacity: int):
        self.minimum = np.asarray(box_minimum, dtype=np.float64)
        self.maximum = np.asarray(box_maximum, dtype=np.float64)
        self.stored_row = np.zeros(int(capacity), dtype=np.int64)

    def add(self, first_row: int, points: np.ndarray) -> np.ndarray:
        """The order (k,) in which the new rows first_row .. first_row + k - 1 are stored."""
        order = np.argsort(morton_codes(points, self.minimum, self.maximum), kind="stable")
        self.stored_row[first_row + order] = first_row + np.arange(len(order))
        return order

    def stored(self, rows: np.ndarray) -> np.ndarray:
        return self.stored_row[np.asarray(rows, dtype=np.int64)]


def coverage_candidates(points: np.ndarray, occupancy: np.ndarray, world_T_cams: np.ndarray | None,
                        K: np.ndarray, height: int, width: int, max_depth: float, threshold: float) -> np.ndarray:
    """(c,) int64 increasing: every proxy that models.coverage_sampling.sample_in_frustums could
    draw for the cameras world_T_cams (C, 4, 4) (normalised): inside one of their frusta within
    max_depth, with occupancy above threshold; a superset by one pixel and a relative 1e-4 of
    depth, so the float32 view-space arithmetic of replay (and its rigid augmentations) cannot
    reach a proxy left out. points (P, 3) normalised, occupancy (P,) as stored (float16).
    Never empty: with no candidate it keeps proxy 0, which then draws nothing (weight 0),
    as with all P proxies. world_T_cams None: every proxy above the threshold, wherever it is
    (explorer.coverage_proxies "all": replay may then score any camera)."""
    from scenes.camera import project

    points = np.asarray(points, dtype=np.float64)
    keep = np.asarray(occupancy, dtype=np.float32) >= np.float32(threshold) * np.float32(1 - 1e-3)
    if world_T_cams is None:
        chosen = np.flatnonzero(keep)
        return chosen if len(chosen) else np.zeros(1, dtype=np.int64)
    seen = np.zeros(len(points), dtype=bool)
    index = np.flatnonzero(keep)
    for world_T_cam in np.asarray(world_T_cams, dtype=np.float64):
        if not len(index):
            break
        uv, z = project(points[index], world_T_cam, K)
        inside = ((z > 0) & (z <= max_depth * (1 + 1e-4)) & (uv[:, 0] >= -1) & (uv[:, 0] <= width + 1)
                  & (uv[:, 1] >= -1) & (uv[:, 1] <= height + 1))
        seen[index[inside]] = True
        index = index[~inside]
    chosen = np.flatnonzero(seen)
    return chosen if len(chosen) else np.zeros(1, dtype=np.int64)
