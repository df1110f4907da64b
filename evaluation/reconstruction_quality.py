"""How good a reconstructed point cloud is, against the scene's true surface (pure functions).

The multi-view-stereo benchmarks' scores (DTU, Tanks and Temples), at a distance threshold tau:

* precision: the share of the cloud's points within tau of the true surface;
* recall: the share of the true surface's points within tau of the cloud;
* F-score: their harmonic mean;
* accuracy and completeness: the mean of each direction's distances; chamfer: their mean.

Which surface each direction reads (evaluation/map_tracker.py feeds them so):

* to the surface (precision, accuracy): the exact distance to the nearest face of the whole scene,
  the ground included: a point rebuilt on the ground is a true point of the map;
* to the cloud (recall, completeness): the distance from each of the coverage's ground-truth points
  (evaluation/surface_points.py: the outer surface of the non-ground geometry inside the scene box)
  to the nearest cloud point, so recall completes the same surface the coverage counts.

Every length, tau included, is a fraction of the scene box diagonal: the callers divide.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

# Thresholds always reported beside the configured one (evaluation.reconstruction_tau), as
# fractions of the box diagonal.
EXTRA_TAUS = (0.01, 0.02)


def reported_taus(tau: float) -> tuple[float, ...]:
    """The thresholds of a report: the configured `tau` first, then EXTRA_TAUS it is not."""
    return (float(tau),) + tuple(t for t in EXTRA_TAUS if not np.isclose(t, tau))


def tau_key(tau: float) -> str:
    """The JSON key of a threshold: its percentage of the box diagonal ("0.5%")."""
    return f"{100 * tau:g}%"


def surface_mesh(triangles: np.ndarray) -> trimesh.Trimesh:
    """One unmerged mesh of triangles (F, 3, 3), for distances_to_surface."""
    triangles = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    if len(triangles) == 0:
        raise ValueError("the true surface has no triangle")
    return trimesh.Trimesh(vertices=triangles.reshape(-1, 3), faces=np.arange(3 * len(triangles)).reshape(-1, 3),
                           process=False)


def distances_to_surface(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """(N,) float64 exact distance from each point (N, 3) to the nearest face of `mesh`."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0)
    _, distance, _ = trimesh.proximity.closest_point(mesh, points)
    return np.asarray(distance, dtype=np.float64)


def distances_to_cloud(queries: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    """(M,) float64 distance from each query (M, 3) to the nearest point of `cloud` (N, 3); inf
    for an empty cloud."""
    queries = np.asarray(queries, dtype=np.float64).reshape(-1, 3)
    cloud = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
    if len(cloud) == 0:
        return np.full(len(queries), np.inf)
    distance, _ = cKDTree(cloud).query(queries)
    return np.asarray(distance, dtype=np.float64)


def fscore(precision: float | None, recall: float | None) -> float | None:
    """2 P R / (P + R); 0 when either is 0 (an empty cloud recalls nothing, whatever its undefined
    precision); None when one is undefined and the other is not 0."""
    if precision == 0 or recall == 0:
        return 0.0
    if precision is None or recall is None:
        return None
    return 2.0 * precision * recall / (precision + recall)


def quality(to_surface: np.ndarray, to_cloud: np.ndarray, taus) -> dict:
    """The scores of a cloud from its two directions' distances, fractions of the box diagonal.

    to_surface: (N,) distance of each (sampled) cloud point to the true surface; to_cloud: (M,)
    distance of each ground-truth point to the cloud (inf where the cloud is empty); taus: the
    thresholds. Returns {"precision", "recall", "fscore"}: {tau_key(tau): value} each, and
    "accuracy", "completeness", "chamfer" (the mean of the two). Undefined values (an empty cloud's
    precision and accuracy, every distance of an empty cloud's completeness) are None.
    """
    to_surface = np.asarray(to_surface, dtype=np.float64).reshape(-1)
    to_cloud = np.asarray(to_cloud, dtype=np.float64).reshape(-1)
    if len(to_cloud) == 0:
        raise ValueError("no ground-truth point to measure recall on")
    out = {"precision": {}, "recall": {}, "fscore": {}}
    for tau in taus:
        key = tau_key(tau)
        precision = float(np.mean(to_surface <= tau)) if len(to_surface) else None
        recall = float(np.mean(to_cloud <= tau))
        out["precision"][key], out["recall"][key] = precision, recall
        out["fscore"][key] = fscore(precision, recall)
    accuracy = float(to_surface.mean()) if len(to_surface) else None
    completeness = float(to_cloud.mean()) if np.all(np.isfinite(to_cloud)) else None
    out["accuracy"], out["completeness"] = accuracy, completeness
    out["chamfer"] = None if accuracy is None or completeness is None else 0.5 * (accuracy + completeness)
    return out
