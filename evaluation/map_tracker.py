"""The reconstruction quality of one trajectory's S_t as it grows (evaluation/reconstruction_quality.py's
scores), measured at the diagnosed decisions and at the end, from ground truth, never trained on.

S_t only grows and the true surface never moves, so each direction is kept up to date rather than
recomputed: a point's distance to the true surface is computed once, when it is first measured; a
ground-truth point's distance to S_t is the minimum of its distance before and its distance to
the rows added since.

The exact point-to-mesh distance (trimesh) costs about 0.1 to 0.4 ms a point on the monuments, and
a cpu-preset trajectory's S_t holds some 10^5 points, so precision and accuracy are measured on a
fixed sample of S_t's rows: every `stride`-th row, with the stride fixed before the first
measurement from S_t's capacity so that at most `sample_points` rows are ever measured. The rows
of a frame come in a random order (models/depth_points.py draws them without replacement), so
the sample is a uniform one. Recall and completeness use every row of S_t.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from evaluation.reconstruction_quality import (distances_to_cloud, distances_to_surface, quality, reported_taus,
                                               surface_mesh)
from evaluation.surface_map import SurfaceMap


@dataclass(frozen=True)
class MapSettings:
    """tau: the headline threshold, a fraction of the box diagonal (evaluation.reconstruction_tau;
    1 % and 2 % are reported beside it); sample_points: the most rows of S_t a trajectory measures
    the exact distance to the true surface of (evaluation.reconstruction_points)."""

    tau: float = 0.005
    sample_points: int = 5000


# Bins of a point's z-depth in the frame it came from, fractions of the box diagonal: where a map's
# precision is lost (the final measurement's precision_by_depth).
DEPTH_BINS = (0.0, 0.1, 0.2, 0.4, 0.7, np.inf)

# The mesh of the scene flown last (its r-tree is built on the first query): every trajectory of
# a scene measures against the same one.
_MESH: dict = {}


def scene_surface_mesh(scene):
    """The mesh of every face of the scene, the ground included, kept for the scene asked last."""
    geometry = scene.geometry
    if _MESH.get("geometry") is not geometry:
        _MESH.clear()
        _MESH.update(geometry=geometry, mesh=surface_mesh(scene.surface_triangles(include_ground=True)))
    return _MESH["mesh"]


def sample_stride(capacity: int | None, sample_points: int) -> int:
    """Every how many rows of S_t the distance to the true surface is measured: at most
    sample_points rows of an S_t holding `capacity` (None: unknown, every row)."""
    if capacity is None or capacity <= sample_points:
        return 1
    return math.ceil(capacity / sample_points)


class MapQuality:
    """The scores of one trajectory's S_t. scene: the Scene (its faces, its box diagonal, the unit
    of every length); truth: (M, 3) world ground-truth points (the coverage's); settings:
    MapSettings; capacity: the rows S_t may hold (sets the sample stride; None: every row)."""

    def __init__(self, scene, truth: np.ndarray, settings: MapSettings, capacity: int | None = None):
        self.scene = scene
        self.scale = float(scene.box.diagonal)
        self.truth = np.asarray(truth, dtype=np.float64).reshape(-1, 3)
        self.taus = reported_taus(settings.tau)
        self.settings = settings
        self.stride = sample_stride(capacity, settings.sample_points)
        self.measured = 0
        self._to_surface: list[np.ndarray] = []
        self._depth: list[np.ndarray] = []
        self.seconds = 0.0
        self._to_cloud = np.full(len(self.truth), np.inf)

    def expect(self, capacity: int | None) -> None:
        """S_t's capacity, learned before the first measurement (the evaluation runner's planner
        builds its S_t at its first decision)."""
        if self.measured:
            raise RuntimeError("the sample stride is fixed before the first measurement")
        self.stride = sample_stride(capacity, self.settings.sample_points)

    def measure(self, surface: SurfaceMap, by_depth: bool = False) -> dict:
        """The scores of S_t as `surface` holds it now: quality()'s dict, plus `points` (rows of
        S_t) and `sampled` (rows measured against the true surface); by_depth: also
        `precision_by_depth`, the sampled rows' precision at tau by their depth in their frame
        (DEPTH_BINS: each bin's `depth` [low, high), `sampled`, `precision`, None when empty)."""
        began = time.perf_counter()
        count = surface.count
        if count > self.measured:
            new = surface.points[self.measured:count].astype(np.float64) * self.scale
            first = -self.measured % self.stride
            sampled = new[first::self.stride]
            if len(sampled):
                self._to_surface.append(distances_to_surface(sampled, scene_surface_mesh(self.scene)) / self.scale)
                self._depth.append(surface.depth[self.measured:count][first::self.stride])
            self._to_cloud = np.minimum(self._to_cloud, distances_to_cloud(self.truth, new) / self.scale)
            self.measured = count
        to_surface = np.concatenate(self._to_surface) if self._to_surface else np.zeros(0)
        out = {"points": int(count), "sampled": int(len(to_surface)), **quality(to_surface, self._to_cloud, self.taus)}
        if by_depth:
            depth = np.concatenate(self._depth) if self._depth else np.zeros(0)
            bins = []
            for low, high in zip(DEPTH_BINS[:-1], DEPTH_BINS[1:]):
                inside = (depth >= low) & (depth < high)
                bins.append({"depth": [low, None if np.isinf(high) else high], "sampled": int(inside.sum()),
                             "precision": float(np.mean(to_surface[inside] <= self.taus[0])) if inside.any() else None})
            out["precision_by_depth"] = bins
        self.seconds += time.perf_counter() - began
        return out
