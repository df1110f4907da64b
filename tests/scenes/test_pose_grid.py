"""Pose grid indexing, the REFERENCE.md neighbour rule (brute force) and interpolation."""

import numpy as np
import pytest

from scenes.camera import world_T_cam_from_pose
from scenes.pose_grid import PoseGrid, interpolate_poses


def _grid(shape=(3, 2, 4, 3, 5), valid_share=1.0, seed=0, up="z"):
    axes = [np.linspace(-1.0, 1.0, n) * (k + 1) for k, n in enumerate(shape[:3])]
    elevations = np.linspace(-60, 60, shape[3])
    azimuths = np.arange(shape[4]) * 360.0 / shape[4]
    grid = PoseGrid(axes, elevations, azimuths, up)
    if valid_share < 1.0:
        valid = np.random.default_rng(seed).random(grid.n_poses) < valid_share
        grid = grid.with_valid(valid)
    return grid


def _brute_force_neighbours(grid: PoseGrid, index: int) -> np.ndarray:
    """Every pose q with exactly one position axis moved by one and at most one
    of (elevation, azimuth) moved by one (azimuth circular), valid only."""
    p = np.array(grid.unravel(index))
    n_az = grid.shape[4]
    found = []
    for q in range(grid.n_poses):
        c = np.array(grid.unravel(q))
        d_pos = np.abs(c[:3] - p[:3])
        if sorted(d_pos.tolist()) != [0, 0, 1]:
            continue
        d_el = abs(c[3] - p[3])
        d_az = min((c[4] - p[4]) % n_az, (p[4] - c[4]) % n_az)
        if (d_el, d_az) in ((0, 0), (1, 0), (0, 1)) and grid.valid[q]:
            found.append(q)
    return np.array(found, dtype=np.int64)


def test_ravel_unravel_round_trip_and_pose_matrices():
    grid = _grid()
    assert grid.n_poses == 3 * 2 * 4 * 3 * 5
    for index in [0, 7, 61, grid.n_poses - 1]:
        coords = grid.unravel(index)
        assert grid.ravel(*coords) == index
        x, y, z = (grid.axis_positions[a][coords[a]] for a in range(3))
        expected = world_T_cam_from_pose([x, y, z], grid.elevations_deg[coords[3]],
                                         grid.azimuths_deg[coords[4]], "z")
        np.testing.assert_allclose(grid.world_T_cam(index), expected)
    indices = np.arange(grid.n_poses)
    np.testing.assert_array_equal(grid.ravel(*grid.unravel(indices)), indices)
    assert grid.position(indices).shape == (grid.n_poses, 3)
    with pytest.raises(IndexError):
        grid.unravel(grid.n_poses)


def test_interior_pose_has_thirty_neighbours():
    grid = _grid(shape=(3, 3, 3, 5, 10))
    centre = grid.ravel(1, 1, 1, 2, 4)
    assert len(grid.neighbours(centre)) == 30
    # A corner with the lowest elevation: 3 position moves x (no change, up, az -1, az +1) = 12.
    corner = grid.ravel(0, 0, 0, 0, 0)
    assert len(grid.neighbours(corner)) == 12


@pytest.mark.parametrize("shape,share", [((3, 2, 4, 3, 5), 1.0), ((3, 2, 4, 3, 5), 0.6),
                                         ((2, 3, 2, 5, 10), 0.8), ((4, 2, 2, 1, 2), 0.7)])
def test_neighbours_match_brute_force_rule(shape, share):
    grid = _grid(shape, share, seed=sum(shape))
    for index in range(0, grid.n_poses, max(1, grid.n_poses // 60)):
        neighbours = grid.neighbours(index)
        np.testing.assert_array_equal(neighbours, _brute_force_neighbours(grid, index))
        assert np.all(np.diff(neighbours) > 0) and neighbours.dtype == np.int64
        positions = grid.position(neighbours)
        assert not np.any(np.all(positions == grid.position(index), axis=1))  # always a move


def test_interpolation_endpoints_linear_position_and_elevation():
    grid = _grid(shape=(3, 3, 3, 5, 10))
    start, end = grid.ravel(0, 1, 1, 1, 2), grid.ravel(1, 1, 1, 2, 3)
    poses = interpolate_poses(grid, start, end, 4)
    assert poses.shape == (4, 4, 4)
    np.testing.assert_array_equal(poses[-1], grid.world_T_cam(end))
    p0, p1 = grid.position(start), grid.position(end)
    np.testing.assert_allclose(poses[1, :3, 3], p0 + 0.5 * (p1 - p0))
    # Halfway: elevation -15 (between -30 and 0), azimuth 90 (between 72 and 108).
    np.testing.assert_allclose(poses[1], world_T_cam_from_pose(p0 + 0.5 * (p1 - p0), -15.0, 90.0, "z"), atol=1e-12)
    assert not np.allclose(poses[0], grid.world_T_cam(start))  # the first frame has left


def test_interpolation_azimuth_wraps_the_short_way():
    grid = _grid(shape=(2, 2, 2, 3, 10))
    start, end = grid.ravel(0, 0, 0, 1, 9), grid.ravel(1, 0, 0, 1, 0)  # 324 -> 0 degrees
    poses = interpolate_poses(grid, start, end, 2)
    forward = poses[0][:3, 2]
    expected = world_T_cam_from_pose(poses[0][:3, 3], 0.0, 342.0, "z")[:3, 2]
    np.testing.assert_allclose(forward, expected, atol=1e-12)
    back = interpolate_poses(grid, end, start, 4)
    np.testing.assert_allclose(back[1][:3, 2], world_T_cam_from_pose([0, 0, 0], 0.0, -18.0, "z")[:3, 2], atol=1e-12)


def test_interpolation_rejects_zero_frames():
    grid = _grid()
    with pytest.raises(ValueError, match="n_frames"):
        interpolate_poses(grid, 0, 1, 0)
