import numpy as np
import pytest

from scenes.camera import (back_project, forward_vector, intrinsics, invert_rigid,
                           project, world_T_cam_from_pose)


@pytest.mark.parametrize("up_axis", ["x", "y", "z"])
def test_pose_axes_are_right_handed_and_forward_matches_angles(up_axis):
    rng = np.random.default_rng(0)
    for _ in range(20):
        elevation = rng.uniform(-80, 80)
        azimuth = rng.uniform(-360, 360)
        world_T_cam = world_T_cam_from_pose(rng.normal(size=3), elevation, azimuth, up_axis)
        rotation = world_T_cam[:3, :3]
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0)
        np.testing.assert_allclose(rotation[:, 2], forward_vector(elevation, azimuth, up_axis))
        up = np.zeros(3)
        up["xyz".index(up_axis)] = 1.0
        # x (right) is horizontal; y (down) points against the up axis.
        assert abs(rotation[:, 0] @ up) < 1e-12
        assert rotation[:, 1] @ up <= 1e-12
        assert np.degrees(np.arcsin(rotation[:, 2] @ up)) == pytest.approx(elevation)


def test_glTF_convention_azimuth_zero_looks_along_z_with_y_up():
    world_T_cam = world_T_cam_from_pose([0, 0, 0], 0.0, 0.0, "y")
    np.testing.assert_allclose(world_T_cam[:3, 2], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(world_T_cam[:3, 1], [0, -1, 0], atol=1e-12)


def test_intrinsics_field_of_view_on_short_side():
    K = intrinsics(256, 456, 60.0)
    # A ray through the top edge (v = 0) of the centre column is 30 degrees off axis.
    assert np.degrees(np.arctan((K[1, 2] - 0.0) / K[1, 1])) == pytest.approx(30.0)
    assert K[0, 2] == 228.0 and K[1, 2] == 128.0 and K[0, 0] == K[1, 1]


def test_project_back_project_round_trip():
    rng = np.random.default_rng(1)
    K = intrinsics(48, 64, 60.0)
    world_T_cam = world_T_cam_from_pose([1.0, -2.0, 0.5], 20.0, 123.0, "z")
    depth = rng.uniform(0.5, 10.0, size=(48, 64))
    points = back_project(depth, world_T_cam, K)
    uv, z = project(points, world_T_cam, K)
    np.testing.assert_allclose(z, depth.reshape(-1), rtol=1e-10)
    cols, rows = np.meshgrid(np.arange(64) + 0.5, np.arange(48) + 0.5)
    np.testing.assert_allclose(uv, np.stack([cols, rows], -1).reshape(-1, 2), atol=1e-9)


def test_invert_rigid_matches_general_inverse():
    world_T_cam = world_T_cam_from_pose([3.0, 1.0, -4.0], -35.0, 200.0, "y")
    np.testing.assert_allclose(invert_rigid(world_T_cam), np.linalg.inv(world_T_cam), atol=1e-12)


def test_points_behind_camera_have_no_pixel():
    K = intrinsics(10, 10)
    uv, z = project(np.array([[0.0, 0.0, -1.0]]), np.eye(4), K)
    assert z[0] == -1.0 and np.all(np.isnan(uv))
