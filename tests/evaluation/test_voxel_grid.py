import numpy as np
import pytest

from evaluation.voxels import (FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid,
                               box_entry_exit)
from scenes.camera import intrinsics, world_T_cam_from_pose
from scenes.types import Box

UNIT = Box(np.zeros(3), np.ones(3))
K = intrinsics(64, 64, 60.0)


def wall_depth(distance):
    """A wall perpendicular to the optical axis: constant z-depth everywhere."""
    return np.full((64, 64), distance, dtype=np.float32)


def slab_states(grid):
    return grid.states.reshape(grid.spec.shape)


def test_grid_spec_over_box_and_indexing():
    spec = GridSpec.over_box(Box(np.zeros(3), np.array([2.0, 1.0, 0.5])), 8)
    assert spec.voxel == pytest.approx(0.25)
    assert spec.shape == (8, 4, 2)
    flat = spec.linear_index(np.array([[0.1, 0.1, 0.1], [1.9, 0.9, 0.4], [2.1, 0.5, 0.2]]))
    assert flat[0] == 0
    assert flat[1] == np.ravel_multi_index((7, 3, 1), (8, 4, 2))
    assert flat[2] == -1


def test_box_entry_exit_closed_form():
    origin = np.array([-1.0, 0.5, 0.5])
    directions = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 0.0, 0.0]])
    t_in, t_out = box_entry_exit(origin, directions, np.zeros(3), np.ones(3))
    assert t_in[0] == pytest.approx(1.0) and t_out[0] == pytest.approx(2.0)
    assert t_out[1] < t_in[1]  # parallel to the box face, outside the slab: misses
    assert t_in[2] == pytest.approx(0.5) and t_out[2] == pytest.approx(1.0)


def test_depth_of_a_wall_frees_the_voxels_in_front_and_occupies_the_wall():
    # camera 1 unit in front of the x = 0 face, looking along +x; the whole
    # 1 x 1 cross-section is inside the 60 degree view from there on
    grid = OccupancyGrid(UNIT, 10)
    world_T_cam = world_T_cam_from_pose([-1.0, 0.5, 0.5], 0.0, 0.0, "z")
    grid.integrate(wall_depth(1.55), world_T_cam, K, sensor_range=10.0, stride=1)
    states = slab_states(grid)
    assert np.all(states[:5] == FREE)
    assert np.all(states[5] == OCCUPIED)
    assert np.all(states[6:] == UNKNOWN)
    assert grid.counts() == {"unknown": 400, "free": 500, "occupied": 100}


def test_sensor_range_limits_what_is_freed_and_a_miss_frees_up_to_the_range():
    grid = OccupancyGrid(UNIT, 10)
    world_T_cam = world_T_cam_from_pose([-1.0, 0.5, 0.5], 0.0, 0.0, "z")
    # hit beyond range: free up to z = 1.25 (x = 0.25, inside slab 2), nothing occupied
    grid.integrate(wall_depth(1.55), world_T_cam, K, sensor_range=1.25, stride=1)
    states = slab_states(grid)
    assert np.all(states[:3] == FREE) and np.all(states[3:] == UNKNOWN)
    grid2 = OccupancyGrid(UNIT, 10)
    grid2.integrate(np.zeros((64, 64), np.float32), world_T_cam, K, sensor_range=1.25, stride=1)
    assert np.array_equal(grid2.states, grid.states)


def test_candidate_scores_unknown_voxels_up_to_the_first_occupied_one():
    grid = OccupancyGrid(UNIT, 10)
    front = world_T_cam_from_pose([-1.0, 0.5, 0.5], 0.0, 0.0, "z")
    back = world_T_cam_from_pose([2.0, 0.5, 0.5], 0.0, 180.0, "z")
    # before any depth: the front camera sees unknown voxels up to the far side
    assert grid.score(front, K, 64, 64, 10.0, 1) == 1000
    grid.integrate(wall_depth(1.55), front, K, 10.0, 1)
    # the front view is now free up to the wall, which blocks the rest
    assert grid.score(front, K, 64, 64, 10.0, 1) == 0
    # from behind, the slabs x = 6..9 are unknown, the wall stops the rays
    assert grid.score(back, K, 64, 64, 10.0, 1) == 400
    # a short range sees only the slabs within it: x >= 0.75 at z <= 1.25
    assert grid.score(back, K, 64, 64, 1.25, 1) == 300
    # a camera looking away sees nothing of the grid
    away = world_T_cam_from_pose([-1.0, 0.5, 0.5], 0.0, 180.0, "z")
    assert grid.score(away, K, 64, 64, 10.0, 1) == 0
