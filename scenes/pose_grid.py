"""The 5D pose grid (x, y, z, elevation, azimuth), its neighbours and the
interpolated flight between two of its poses."""

from __future__ import annotations

import numpy as np

from scenes.camera import world_T_cam_from_pose


def _position_offsets() -> np.ndarray:
    offsets = []
    for axis in range(3):
        for step in (-1, 1):
            offset = np.zeros(3, dtype=np.int64)
            offset[axis] = step
            offsets.append(offset)
    return np.array(offsets)


# REFERENCE.md "candidate poses": exactly one position axis moved by +-1 and
# at most one of elevation / azimuth moved by +-1: 6 x 5 = 30 offsets.
POSITION_OFFSETS = _position_offsets()
ROTATION_OFFSETS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)


class PoseGrid:
    """Discrete camera poses: positions on a 3D grid times orientations.

    shape: (nx, ny, nz, n_elevations, n_azimuths), the first three along the
        world x, y, z axes.
    axis_positions: grid coordinates along world x, y, z ((nx,), (ny,), (nz,)).
    elevations_deg (n_el,), azimuths_deg (n_az,): orientation angles about
        up_axis (scenes/camera.py). Azimuths are evenly spaced round the circle.
    valid: (n_poses,) bool, False for poses inside or too close to geometry.
    Index order is C order over shape (azimuth fastest).
    """

    def __init__(self, axis_positions, elevations_deg, azimuths_deg, up_axis: str,
                 valid: np.ndarray | None = None):
        self.axis_positions = tuple(np.asarray(a, dtype=np.float64).reshape(-1) for a in axis_positions)
        self.elevations_deg = np.asarray(elevations_deg, dtype=np.float64).reshape(-1)
        self.azimuths_deg = np.asarray(azimuths_deg, dtype=np.float64).reshape(-1)
        if len(self.axis_positions) != 3 or min(len(a) for a in self.axis_positions) < 1:
            raise ValueError("axis_positions needs three non-empty axes")
        if len(self.elevations_deg) < 1 or len(self.azimuths_deg) < 1:
            raise ValueError("the grid needs at least one elevation and one azimuth")
        self.up_axis = up_axis
        self.shape = tuple(len(a) for a in self.axis_positions) + (
            len(self.elevations_deg), len(self.azimuths_deg))
        self.n_poses = int(np.prod(self.shape))
        if valid is None:
            valid = np.ones(self.n_poses, dtype=bool)
        valid = np.asarray(valid, dtype=bool).reshape(-1)
        if valid.shape != (self.n_poses,):
            raise ValueError(f"valid must have shape ({self.n_poses},), got {valid.shape}")
        self.valid = valid

    def with_valid(self, valid: np.ndarray) -> "PoseGrid":
        return PoseGrid(self.axis_positions, self.elevations_deg, self.azimuths_deg, self.up_axis, valid)

    @property
    def n_positions(self) -> int:
        return int(np.prod(self.shape[:3]))

    def ravel(self, ix, iy, iz, ie, ia):
        """Flat pose index (int or int64 array) of grid coordinates."""
        index = np.ravel_multi_index((ix, iy, iz, ie, ia), self.shape)
        return int(index) if np.ndim(index) == 0 else index.astype(np.int64)

    def unravel(self, index):
        """(ix, iy, iz, ie, ia) of flat pose index(es)."""
        index = np.asarray(index)
        if np.any(index < 0) or np.any(index >= self.n_poses):
            raise IndexError(f"pose index out of range [0, {self.n_poses})")
        parts = np.unravel_index(index, self.shape)
        return tuple(int(p) for p in parts) if index.ndim == 0 else tuple(p.astype(np.int64) for p in parts)

    def position(self, index) -> np.ndarray:
        """Camera centre(s) (..., 3) of pose index(es)."""
        ix, iy, iz, _, _ = self.unravel(index)
        x, y, z = self.axis_positions
        return np.stack([x[ix], y[iy], z[iz]], axis=-1)

    def angles(self, index) -> tuple[np.ndarray, np.ndarray]:
        """(elevation_deg, azimuth_deg) of pose index(es)."""
        _, _, _, ie, ia = self.unravel(index)
        return self.elevations_deg[ie], self.azimuths_deg[ia]

    def world_T_cam(self, index) -> np.ndarray:
        """world_T_cam (..., 4, 4) of pose index(es)."""
        elevation, azimuth = self.angles(index)
        return world_T_cam_from_pose(self.position(index), elevation, azimuth, self.up_axis)

    def neighbour_candidates(self, index: int) -> np.ndarray:
        """(k,) sorted distinct neighbour indices by the REFERENCE.md rule, validity ignored.

        One position axis moved by +-1 (clamped to the grid: a move off the
        grid leaves the position unchanged and is dropped, as every offset
        without translation is), with elevation or azimuth moved by at most
        one step (elevation clamped, azimuth wrapping round).
        """
        coords = np.array(self.unravel(int(index)), dtype=np.int64)
        n_el, n_az = self.shape[3], self.shape[4]
        positions = np.clip(coords[:3] + POSITION_OFFSETS, 0, np.array(self.shape[:3]) - 1)
        moved = np.any(positions != coords[:3], axis=1)
        positions = positions[moved]
        elevations = np.clip(coords[3] + ROTATION_OFFSETS[:, 0], 0, n_el - 1)
        azimuths = (coords[4] + ROTATION_OFFSETS[:, 1]) % n_az
        p = np.repeat(positions, len(ROTATION_OFFSETS), axis=0)
        e = np.tile(elevations, len(positions))
        a = np.tile(azimuths, len(positions))
        return np.unique(np.ravel_multi_index((p[:, 0], p[:, 1], p[:, 2], e, a), self.shape)).astype(np.int64)

    def neighbours(self, index: int) -> np.ndarray:
        """(k,) int64 sorted valid neighbours of a pose (see neighbour_candidates)."""
        candidates = self.neighbour_candidates(index)
        return candidates[self.valid[candidates]]


def _short_way(from_deg: float, to_deg: float) -> float:
    """Signed azimuth change in (-180, 180] from from_deg to to_deg."""
    delta = (to_deg - from_deg) % 360.0
    return delta - 360.0 if delta > 180.0 else delta


def interpolate_poses(grid: PoseGrid, from_index: int, to_index: int, n_frames: int) -> np.ndarray:
    """(n_frames, 4, 4) world_T_cam of the frames captured flying between two poses.

    Frame k (1..n_frames) sits at fraction k / n_frames of the way, linear in
    position, elevation and azimuth (azimuth the short way round); the last
    frame is exactly the target pose.
    """
    if int(n_frames) < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    start, end = grid.position(int(from_index)), grid.position(int(to_index))
    (el0, az0), (el1, az1) = grid.angles(int(from_index)), grid.angles(int(to_index))
    fractions = np.arange(1, int(n_frames) + 1, dtype=np.float64) / int(n_frames)
    positions = start + fractions[:, None] * (end - start)
    elevations = el0 + fractions * (el1 - el0)
    azimuths = az0 + fractions * _short_way(float(az0), float(az1))
    poses = world_T_cam_from_pose(positions, elevations, azimuths, grid.up_axis)
    poses[-1] = grid.world_T_cam(int(to_index))
    return poses
