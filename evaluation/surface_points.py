"""Ground-truth surface points: area-weighted samples thinned to a uniform density."""

from __future__ import annotations

import numpy as np

from scenes.types import Box

# Area sampling is oversampled by this factor, then thinned: one point per
# voxel of a grid sized so that about n_points voxels are occupied, which
# removes the clumps of plain random sampling (a blue-noise-like spread).
OVERSAMPLING = 4


def triangle_areas(triangles: np.ndarray) -> np.ndarray:
    """Areas (F,) of triangles (F, 3, 3)."""
    edge_a = triangles[:, 1] - triangles[:, 0]
    edge_b = triangles[:, 2] - triangles[:, 0]
    return 0.5 * np.linalg.norm(np.cross(edge_a, edge_b), axis=1)


def sample_on_triangles(triangles: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points (n, 3) uniform by area on the union of the triangles (F, 3, 3)."""
    areas = triangle_areas(triangles)
    total = areas.sum()
    if not np.isfinite(total) or total <= 0:
        raise ValueError("the surface has no area to sample points on")
    chosen = rng.choice(len(triangles), size=n, p=areas / total)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    corners = triangles[chosen]
    # Square-root warp makes the barycentric samples uniform over each triangle.
    return ((1 - r1)[:, None] * corners[:, 0] + (r1 * (1 - r2))[:, None] * corners[:, 1]
            + (r1 * r2)[:, None] * corners[:, 2])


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
                          seed: int) -> np.ndarray:
    """Ground-truth points (N, 3), N <= n_points, on the triangles inside the box.

    triangles: (F, 3, 3) world coordinates (e.g. Scene.surface_triangles()).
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
    inside = []
    count = 0
    for _ in range(50):
        batch = sample_on_triangles(triangles, wanted, rng)
        batch = batch[box.contains(batch)]
        inside.append(batch)
        count += len(batch)
        if count >= wanted:
            break
    points = np.concatenate(inside)[:wanted]
    if len(points) == 0:
        raise ValueError("the surface inside the scene box has no area")
    kept = thin_uniform(points, n_points, box)
    return points[kept]
