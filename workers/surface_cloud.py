"""The reconstructed surface S_t, its cell-filtered version S'_t, and coverage targets.

Everything is in normalised units (scene lengths divided by the box diagonal).

S_t holds every back-projected point of the trajectory, in arrival order (its
rows are what the memory appends). Depth maps sample the surface unevenly (a
close frame puts many points on a small area), so two things are built on a
uniform footing instead (paper, appendix "Pseudo-GT surface coverage gain"):

- S'_t, the cloud the occupancy network reads: the box is cut into about
  `cells` cells, each holding at most `cell_capacity` points. Pending points
  of S_t are offered progressively (`refill_points` per step) and periodically
  all at once (every `refill_every` steps); each offer goes round-robin over
  cells, the least-filled first, so dense regions cannot crowd out sparse ones.
  A point that finds its cell full is dropped for good (cells never empty).
  S'_t only grows, so the learner rebuilds it from the appended row indices.
- Coverage targets: a frame's gain counts its new surface points (farther than
  epsilon from S_t, inside the box) at one point per epsilon-sized cell of the
  box, a uniform density whatever the viewing distance.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from models.surface_gain import in_box, surface_gain


def cell_grid_shape(extent: np.ndarray, cells: int) -> np.ndarray:
    """(3,) cells per axis, proportional to the box extent, about `cells` in total."""
    extent = np.asarray(extent, dtype=np.float64)
    side = (float(np.prod(extent)) / max(int(cells), 1)) ** (1.0 / 3.0)
    return np.maximum(1, np.round(extent / side)).astype(np.int64)


def cell_index(points: np.ndarray, minimum: np.ndarray, extent: np.ndarray,
               shape: np.ndarray) -> np.ndarray:
    """(N,) flat cell of each point (N, 3); points outside the box go to the nearest cell."""
    ijk = np.floor((points - minimum) / extent * shape).astype(np.int64)
    ijk = np.clip(ijk, 0, shape - 1)
    return np.ravel_multi_index(ijk.T, tuple(shape))


class SurfaceCloud:
    """S_t (rows in arrival order) and the cell-filtered S'_t of one trajectory.

    box_minimum, box_maximum: (3,) the scene box in normalised units.
    capacity: most rows S_t may hold; points past it are not stored (counted in `dropped`).
    """

    def __init__(self, box_minimum: np.ndarray, box_maximum: np.ndarray, cells: int,
                 cell_capacity: int, epsilon: float, capacity: int, seed: int = 0):
        self.minimum = np.asarray(box_minimum, dtype=np.float64)
        self.maximum = np.asarray(box_maximum, dtype=np.float64)
        self.extent = self.maximum - self.minimum
        self.shape = cell_grid_shape(self.extent, cells)
        self.cell_capacity = int(cell_capacity)
        self.epsilon = float(epsilon)
        self.capacity = int(capacity)
        self.points = np.zeros((self.capacity, 3), dtype=np.float32)
        self.frame = np.zeros(self.capacity, dtype=np.int32)
        self.count = 0
        self.dropped = 0
        self.cell_counts = np.zeros(int(np.prod(self.shape)), dtype=np.int64)
        self.filtered_rows = np.zeros(0, dtype=np.int64)
        self.pending = np.zeros(0, dtype=np.int64)
        self._tree = None   # KD-tree of S_t, rebuilt after S_t grows
        self.rng = np.random.default_rng(seed)

    def in_box(self, points: np.ndarray) -> np.ndarray:
        return in_box(points, self.minimum, self.maximum)

    def _surface_tree(self) -> cKDTree | None:
        if not self.count:
            return None
        if self._tree is None:
            self._tree = cKDTree(self.points[:self.count])
        return self._tree

    def coverage_gain(self, points: np.ndarray) -> int:
        """Pseudo-GT coverage gain of a frame whose back-projected points are (M, 3): its new
        points counted at one per epsilon cell (a uniform density on the surface;
        models.surface_gain, which replay shares)."""
        return surface_gain(points, self._surface_tree(), self.minimum, self.maximum, self.epsilon)

    def add(self, points: np.ndarray, frame_index: int) -> tuple[int, int]:
        """Append points (M, 3) seen in frame `frame_index` to S_t; returns the new rows [a, b).

        The rows become pending for S'_t.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        room = self.capacity - self.count
        if len(points) > room:
            self.dropped += len(points) - room
            points = points[:room]
        start, end = self.count, self.count + len(points)
        self.points[start:end] = points
        self.frame[start:end] = frame_index
        self.count = end
        if len(points):
            self._tree = None
            self.pending = np.concatenate([self.pending, np.arange(start, end)])
        return start, end

    def offer(self, limit: int | None) -> np.ndarray:
        """Offer pending points to their cells, at most `limit` accepted (None: no limit).

        Round-robin over cells, least-filled first: a point's priority is its cell's
        count plus its (random) rank among the pending points of that cell. Returns the
        rows that joined S'_t, in joining order.
        """
        if self.pending.size == 0:
            return np.zeros(0, dtype=np.int64)
        rows = self.rng.permutation(self.pending)
        in_box = self.in_box(self.points[rows])
        rows = rows[in_box]
        cells = cell_index(self.points[rows].astype(np.float64), self.minimum, self.extent, self.shape)
        order = np.argsort(cells, kind="stable")
        rows, cells = rows[order], cells[order]
        first_of_cell = np.searchsorted(cells, cells, side="left")
        rank = np.arange(len(cells)) - first_of_cell
        priority = self.cell_counts[cells] + rank
        fits = priority < self.cell_capacity
        by_priority = np.argsort(priority, kind="stable")
        by_priority = by_priority[fits[by_priority]]
        taken = by_priority if limit is None else by_priority[:int(limit)]
        joined = rows[taken]
        np.add.at(self.cell_counts, cells[taken], 1)
        # Points whose cell is now full never will join (cells only fill up); points
        # outside the box never join; the others wait for the next offer.
        left = np.ones(len(rows), dtype=bool)
        left[taken] = False
        left &= self.cell_counts[cells] < self.cell_capacity
        self.pending = np.sort(rows[left])
        self.filtered_rows = np.concatenate([self.filtered_rows, joined])
        return joined

    def filtered(self) -> np.ndarray:
        """S'_t as (M, 3) float32 points."""
        return self.points[self.filtered_rows]
