"""Ground-truth surface points: area-weighted samples thinned to a uniform density."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.types import Box

# Area sampling is oversampled by this factor, then thinned: one point per
# voxel of a grid sized so that about n_points voxels are occupied, which
# removes the clumps of plain random sampling (a blue-noise-like spread).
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


def _one_per_cell(points: np.ndarray, cell: float, origin: np.ndarray) -> np.ndarray:
    """Indices of one point per occupied cubic cell: the one nearest the cell
    centre, which keeps kept points apart better than an arbitrary pick."""
    scaled = (points - origin) / cell
    cells = np.floor(scaled).astype(np.int64)
    offcentre = np.sum((scaled - cells - 0.5) ** 2, axis=1)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = cells[:, 0] + span[0] * (cells[:, 1] + span[1] * cells[:, 2])
    order = np.lexsort((offcentre, keys))
    _, first = np.unique(keys[order], return_index=True)
    return np.sort(order[first])


def thin_uniform(points: np.ndarray, n_points: int, box: Box) -> np.ndarray:
    """Indices of about n_points points spread uniformly (one per cell).

    The cell size is found by bisection so that the number of occupied cells
    is the largest not above n_points (within the bisection's resolution).
    """
    if len(points) <= n_points:
        return np.arange(len(points))
    low, high = box.diagonal * 1e-6, box.diagonal
    best = _one_per_cell(points, high, box.minimum)
    for _ in range(40):
        middle = np.sqrt(low * high)
        kept = _one_per_cell(points, middle, box.minimum)
        if len(kept) > n_points:
            low = middle
        else:
            high = middle
            best = kept
            if len(kept) >= 0.98 * n_points:
                break
    return best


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
    count = 0
    for _ in range(50):
        batch, faces = sample_on_triangles(triangles, wanted, rng, return_faces=True)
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
    kept = thin_uniform(points, n_points, box)
    return SurfacePoints(points=points[kept], outward=outward[kept])
