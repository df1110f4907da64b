"""Ground-truth surface points: area-weighted samples thinned to a uniform density."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from scenes.types import Box

# Area sampling is oversampled by this factor, then thinned by Poisson-disk
# selection, which removes the clumps of plain random sampling.
OVERSAMPLING = 4
# Offset along the normal, a fraction of the box diagonal, at which both sides
# of a sampled point are probed to tell buried faces from the outer surface.
BURIED_TEST_OFFSET = 1e-3


def triangle_areas(triangles: np.ndarray) -> np.ndarray:
    """Areas (F,) of triangles (F, 3, 3)."""
    edge_a = triangles[:, 1] - triangles[:, 0]
    edge_b = triangles[:, 2] - triangles[:, 0]
    return 0.5 * np.linalg.norm(np.cross(edge_a, edge_b), axis=1)


def sample_on_triangles(triangles: np.ndarray, n: int, rng: np.random.Generator,
                        return_faces: bool = False):
    """n points (n, 3) uniform by area on the union of the triangles (F, 3, 3)
    (and the (n,) index of each point's triangle when return_faces)."""
    areas = triangle_areas(triangles)
    total = areas.sum()
    if not np.isfinite(total) or total <= 0:
        raise ValueError("the surface has no area to sample points on")
    chosen = rng.choice(len(triangles), size=n, p=areas / total)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    corners = triangles[chosen]
    # Square-root warp makes the barycentric samples uniform over each triangle.
    points = ((1 - r1)[:, None] * corners[:, 0] + (r1 * (1 - r2))[:, None] * corners[:, 1]
              + (r1 * r2)[:, None] * corners[:, 2])
    return (points, chosen) if return_faces else points


def unit_normals(triangles: np.ndarray) -> np.ndarray:
    """(F, 3) unit normals (by winding; zero for degenerate triangles)."""
    normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    return np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)


def outer_surface(points: np.ndarray, normals: np.ndarray, inside, offset: float):
    """Which points lie on the outer surface, and their outward normals.

    A face of one part that lies inside another part (procedural scenes and
    many assets are unions of overlapping solids) is never visible: such a
    point has solid on both sides, i.e. both probes a small offset along the
    face normal are inside. Where exactly one probe is inside, the outward
    normal points to the other (whatever the winding order). A thin open
    sheet (both probes outside) is kept, with a zero normal: seen from both
    sides.

    Returns ``(keep (N,) bool, outward (N, 3))``.
    """
    ahead = inside(points + offset * normals)
    behind = inside(points - offset * normals)
    keep = ~(ahead & behind)
    sign = np.where(behind & ~ahead, 1.0, np.where(ahead & ~behind, -1.0, 0.0))
    return keep, sign[:, None] * normals


@dataclass(frozen=True)
class SurfacePoints:
    """Ground-truth surface points of a scene.

    points: (N, 3) float64 world coordinates.
    outward: (N, 3) unit outward normals; zero where the side is unknown
      (no inside test given) or the surface is a two-sided open sheet.
    """

    points: np.ndarray
    outward: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def poisson_disk_subset(points: np.ndarray, radius: float, rng: np.random.Generator) -> np.ndarray:
    """Indices of a maximal subset of points no two of which are closer than radius.

    The greedy random-order (random sequential adsorption) rule, computed in
    parallel rounds (Luby): an undecided point whose random priority beats
    all its undecided neighbours is kept and its neighbours dropped. The
    rule only looks at distances, so the density it leaves does not depend
    on how a surface is oriented (a voxel grid would favour slanted faces).
    """
    count = len(points)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    first, second = pairs[:, 0], pairs[:, 1]
    priority = rng.permutation(count)
    undecided, kept = np.ones(count, dtype=bool), np.zeros(count, dtype=bool)
    while undecided.any():
        live = undecided[first] & undecided[second]
        a, b = first[live], second[live]
        beaten = np.zeros(count, dtype=bool)
        a_loses = priority[a] > priority[b]
        beaten[a[a_loses]] = True
        beaten[b[~a_loses]] = True
        winners = undecided & ~beaten
        kept |= winners
        undecided &= ~winners
        undecided[b[winners[a]]] = False
        undecided[a[winners[b]]] = False
    return np.flatnonzero(kept)


# Kept points times radius^2 per unit area for random sequential adsorption
# from a 4x oversampled cloud (measured: 0.53 - 0.57); the first radius guess.
PACKING = 0.55


def thin_uniform(points: np.ndarray, n_points: int, area: float,
                 rng: np.random.Generator) -> np.ndarray:
    """Indices of about n_points points (at most n_points) spread evenly.

    A Poisson-disk subset with a radius sized for n_points on the given
    surface area; the radius shrinks while too few points survive, and a
    uniform random choice trims any excess (which keeps the spread even).
    """
    if len(points) <= n_points:
        return np.arange(len(points))
    radius = np.sqrt(PACKING * area / n_points)
    kept = poisson_disk_subset(points, radius, rng)
    for _ in range(4):
        if len(kept) >= n_points:
            break
        radius *= 0.97 * np.sqrt(len(kept) / n_points)
        kept = poisson_disk_subset(points, radius, rng)
    if len(kept) > n_points:
        kept = np.sort(rng.choice(kept, size=n_points, replace=False))
    return kept


def sample_surface_points(triangles: np.ndarray, box: Box, n_points: int,
                          seed: int, inside=None) -> SurfacePoints:
    """Ground-truth points, N <= n_points, on the triangles inside the box.

    triangles: (F, 3, 3) world coordinates (e.g. Scene.surface_triangles()).
    inside: optional callable (M, 3) -> (M,) bool (e.g. Scene.inside); when
    given, points buried inside the geometry are rejected and the outward
    side of each point is found (outer_surface).
    Sampling is by face area, restricted to the box (points outside are
    rejected, so a face partly in the box contributes its inner area only),
    then thinned to a uniform density.
    """
    triangles = np.asarray(triangles, dtype=np.float64)
    if triangles.ndim != 3 or triangles.shape[1:] != (3, 3) or len(triangles) == 0:
        raise ValueError(f"triangles must be (F, 3, 3) with F > 0, got {triangles.shape}")
    if not np.all(np.isfinite(triangles)):
        raise ValueError("triangles contain non-finite coordinates")
    if n_points < 1:
        raise ValueError(f"n_points must be positive, got {n_points}")
    lo = triangles.min(axis=1)
    hi = triangles.max(axis=1)
    touching = np.all((hi >= box.minimum) & (lo <= box.maximum), axis=1)
    if not np.any(touching):
        raise ValueError(f"no surface inside the scene box {box.minimum} .. {box.maximum}")
    triangles = triangles[touching]
    rng = np.random.default_rng(seed)
    wanted = OVERSAMPLING * n_points
    normals = unit_normals(triangles)
    offset = BURIED_TEST_OFFSET * box.diagonal
    batches = []
    count = drawn = 0
    for _ in range(50):
        batch, faces = sample_on_triangles(triangles, wanted, rng, return_faces=True)
        drawn += wanted
        keep = box.contains(batch)
        batch, outward = batch[keep], np.zeros((int(keep.sum()), 3))
        if inside is not None and len(batch):
            keep, outward = outer_surface(batch, normals[faces[keep]], inside, offset)
            batch, outward = batch[keep], outward[keep]
        batches.append((batch, outward))
        count += len(batch)
        if count >= wanted:
            break
    points = np.concatenate([b[0] for b in batches])[:wanted]
    outward = np.concatenate([b[1] for b in batches])[:wanted]
    if len(points) == 0:
        raise ValueError("the surface inside the scene box has no area"
                         + (" outside the geometry" if inside is not None else ""))
    # The kept share of the draws estimates the outer area inside the box.
    area = triangle_areas(triangles).sum() * count / drawn
    kept = thin_uniform(points, n_points, area, rng)
    return SurfacePoints(points=points[kept], outward=outward[kept])
