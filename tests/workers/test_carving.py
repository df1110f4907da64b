import numpy as np
import pytest

from scenes.camera import intrinsics, world_T_cam_from_pose
from workers.carving import carved_occupancy, carving_update, view_points, visible_for_history

K = intrinsics(40, 60, 60.0)


def wall_view(points_cam, wall_depth=5.0, sensor_range=50.0):
    depth = np.full((40, 60), wall_depth)
    return view_points(np.asarray(points_cam, dtype=float), depth, np.eye(4), K, sensor_range)


def test_points_in_front_of_the_wall_are_carved_and_behind_are_kept():
    view = wall_view([[0, 0, 3.0], [0, 0, 4.9], [0, 0, 7.0], [100, 0, 7.0], [0, 0, -2.0]])
    np.testing.assert_array_equal(view.in_view, [True, True, True, False, False])
    in_view, behind = carving_update(view, tolerance=0.2)
    np.testing.assert_array_equal(in_view, [1, 1, 1, 0, 0])
    np.testing.assert_array_equal(behind, [0, 1, 1, 0, 0])


def test_sensor_range_and_unusable_pixels_say_nothing():
    view = wall_view([[0, 0, 3.0]], wall_depth=80.0, sensor_range=50.0)
    assert not view.in_view[0]
    depth = np.zeros((40, 60))
    assert not view_points(np.array([[0, 0, 3.0]]), depth, np.eye(4), K, 50.0).in_view[0]


def test_score_based_carving_tolerates_a_few_wrong_depth_maps():
    n_in_view = np.array([20, 20, 20, 0])
    n_behind = np.array([20, 19, 18, 0])
    occupied, known = carved_occupancy(n_in_view, n_behind, threshold=0.95)
    np.testing.assert_array_equal(occupied, [True, True, False, False])
    np.testing.assert_array_equal(known, [True, True, True, False])
    with pytest.raises(ValueError, match="threshold"):
        carved_occupancy(n_in_view, n_behind, threshold=1.5)


def test_history_skips_a_point_hidden_behind_a_wall():
    view = wall_view([[0, 0, 4.0], [0, 0, 5.1], [0, 0, 9.0]])
    np.testing.assert_array_equal(visible_for_history(view, tolerance=0.25), [True, True, False])


def test_view_points_matches_projection_in_a_posed_camera():
    world_T_cam = world_T_cam_from_pose([2.0, -1.0, 0.5], 10.0, 40.0, "z")
    point_cam = np.array([0.3, -0.2, 4.0])
    point_world = world_T_cam[:3, :3] @ point_cam + world_T_cam[:3, 3]
    depth = np.full((40, 60), 6.0)
    view = view_points(point_world[None], depth, world_T_cam, K, 50.0)
    assert view.in_view[0]
    assert view.point_depth[0] == pytest.approx(4.0)
    assert view.surface_depth[0] == pytest.approx(6.0)
