"""Renderer against closed forms: plane and box depth, texture and colour lookup, shading."""

import numpy as np
import pytest
import trimesh

from scenes.camera import forward_vector, intrinsics, pixel_rays, world_T_cam_from_pose
from scenes.loading import mesh_from_trimesh
from scenes.mesh import MeshPart, SceneMesh
from scenes.raycast import SceneGeometry
from scenes.render import Renderer, Shading

H, W = 36, 64
K = intrinsics(H, W, 60.0)


def _renderer(parts, up="z", shading=Shading()):
    return Renderer(SceneGeometry(SceneMesh(tuple(parts), "test", up)), up, shading)


def _quad(corners, **appearance):
    return MeshPart(vertices=np.asarray(corners, float), faces=np.array([[0, 1, 2], [0, 2, 3]]),
                    name="quad", **appearance)


def _light(normal, shading):
    sun = forward_vector(shading.sun_elevation_deg, shading.sun_azimuth_deg, "z")
    return shading.ambient + (1 - shading.ambient) * max(0.0, float(np.dot(normal, sun)))


def test_plane_depth_matches_closed_form():
    half = 1e4
    plane = _quad([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]],
                  face_colors=np.full((2, 3), 200, np.uint8))
    renderer = _renderer([plane])
    height = 3.7
    world_T_cam = world_T_cam_from_pose([0.3, -1.2, height], -25.0, 40.0, "z")
    frame = renderer.render(world_T_cam, K, H, W)
    rays_world = pixel_rays(H, W, K) @ world_T_cam[:3, :3].T
    # Camera rays have z_cam = 1, so the ray parameter down to z = 0 is the z-depth.
    expected_mask = rays_world[..., 2] < 0
    expected = np.where(expected_mask, height / np.maximum(-rays_world[..., 2], 1e-12), 0.0)
    np.testing.assert_array_equal(frame.mask, expected_mask)
    np.testing.assert_allclose(frame.depth, expected, rtol=1e-5)
    assert frame.depth.dtype == np.float32 and frame.rgb.dtype == np.uint8
    np.testing.assert_array_equal(frame.rgb[~frame.mask],
                                  np.broadcast_to(Shading().sky_rgb, (int((~frame.mask).sum()), 3)))


def test_box_depth_matches_closed_form():
    cube = mesh_from_trimesh(trimesh.creation.box(extents=(1, 1, 1)), up_axis="z")
    renderer = Renderer(SceneGeometry(cube), "z")
    distance = 3.0
    world_T_cam = world_T_cam_from_pose([-distance, 0, 0], 0.0, 0.0, "z")  # looks along +x
    frame = renderer.render(world_T_cam, K, H, W)
    rays = pixel_rays(H, W, K)  # camera frame, z = 1: x right (world -y), y down (world -z)
    face_depth = distance - 0.5
    on_face = (np.abs(rays[..., 0] * face_depth) < 0.5) & (np.abs(rays[..., 1] * face_depth) < 0.5)
    # Away from the silhouette every ray either hits the front face or nothing.
    margin = 1.5 / K[0, 0] * face_depth
    clear = np.abs(np.maximum(np.abs(rays[..., 0]), np.abs(rays[..., 1])) * face_depth - 0.5) > margin
    np.testing.assert_array_equal(frame.mask[clear], on_face[clear])
    np.testing.assert_allclose(frame.depth[on_face], face_depth, rtol=1e-6)
    assert on_face.sum() > 50


def test_textured_part_keeps_texture_colours_with_lambert_shading():
    texture = np.zeros((4, 8, 3), np.uint8)
    texture[:, :4] = (220, 30, 40)  # left half of the image (u < 0.5)
    texture[:, 4:] = (20, 60, 230)
    # A wall at x = 0 facing -x, uv: u along +y, v along +z.
    wall = _quad([[0, -1, -1], [0, -1, 1], [0, 1, 1], [0, 1, -1]],
                 uv=np.array([[0, 0], [0, 1], [1, 1], [1, 0.0]]), texture=texture)
    shading = Shading(sun_elevation_deg=20.0, sun_azimuth_deg=170.0, ambient=0.3)
    renderer = _renderer([wall], shading=shading)
    world_T_cam = world_T_cam_from_pose([-3, 0, 0], 0.0, 0.0, "z")  # camera right is world -y
    frame = renderer.render(world_T_cam, K, H, W)
    light = _light(np.array([-1.0, 0, 0]), shading)
    row = H // 2
    # Camera right = world -y, so the image's left side shows +y: u > 0.5 (blue).
    left, right = frame.rgb[row, W // 2 - 8], frame.rgb[row, W // 2 + 8]
    np.testing.assert_allclose(left, np.array([20, 60, 230]) * light, atol=1.0)
    np.testing.assert_allclose(right, np.array([220, 30, 40]) * light, atol=1.0)


def test_vertex_colours_interpolate_and_face_colours_are_flat():
    red, blue = np.array([255, 0, 0]), np.array([0, 0, 255])
    wall = _quad([[0, -1, -1], [0, -1, 1], [0, 1, 1], [0, 1, -1]],
                 vertex_colors=np.array([red, red, blue, blue], np.uint8))
    shading = Shading(ambient=1.0)
    frame = _renderer([wall], shading=shading).render(world_T_cam_from_pose([-3, 0, 0], 0.0, 0.0, "z"), K, H, W)
    row = frame.rgb[H // 2]
    # Across the wall colour goes from blue (+y, image left) to red (image right), linearly.
    columns = np.flatnonzero(frame.mask[H // 2])
    assert row[columns[0], 2] > 200 and row[columns[-1], 0] > 200
    assert row[W // 2, 0] == pytest.approx(127.5, abs=12) and row[W // 2, 2] == pytest.approx(127.5, abs=12)
    flat = _quad([[0, -1, -1], [0, -1, 1], [0, 1, 1], [0, 1, -1]], face_colors=np.array([red, red], np.uint8))
    frame = _renderer([flat], shading=shading).render(world_T_cam_from_pose([-3, 0, 0], 0.0, 0.0, "z"), K, H, W)
    assert np.all(frame.rgb[frame.mask] == red)


def test_each_part_keeps_its_own_texture():
    green = np.full((2, 2, 3), (10, 200, 10), np.uint8)
    purple = np.full((2, 2, 3), (160, 20, 200), np.uint8)
    uv = np.array([[0, 0], [0, 1], [1, 1], [1, 0.0]])
    near = _quad([[0, -1, -1], [0, -1, 1], [0, 0, 1], [0, 0, -1]], uv=uv, texture=green)
    far = _quad([[1, 0, -1], [1, 0, 1], [1, 1, 1], [1, 1, -1]], uv=uv, texture=purple)
    shading = Shading(ambient=1.0)
    frame = _renderer([near, far], shading=shading).render(
        world_T_cam_from_pose([-3, 0, 0], 0.0, 0.0, "z"), K, H, W)
    row = H // 2
    # World -y is image right: the near part (y < 0) on the right, the far one (y > 0) on the left.
    np.testing.assert_array_equal(frame.rgb[row, W // 2 + 4], (10, 200, 10))
    np.testing.assert_array_equal(frame.rgb[row, W // 2 - 4], (160, 20, 200))
    assert frame.depth[row, W // 2 - 4] == pytest.approx(4.0, rel=1e-5)
    assert frame.depth[row, W // 2 + 4] == pytest.approx(3.0, rel=1e-5)


def test_render_rejects_bad_pose():
    renderer = _renderer([_quad([[0, -1, -1], [0, -1, 1], [0, 1, 1], [0, 1, -1]],
                                face_colors=np.zeros((2, 3), np.uint8))])
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="world_T_cam"):
        renderer.render(bad, K, H, W)


def test_bilinear_texture_lookup_interpolates_between_texel_centres():
    texture = np.array([[[0, 0, 0], [240, 240, 240]]], np.uint8)  # 1 x 2 texels
    # u runs from 0.25 (first texel centre) to 0.75 (second) across the wall, along +y.
    wall = _quad([[0, -1, -1], [0, -1, 1], [0, 1, 1], [0, 1, -1]],
                 uv=np.array([[0.25, 0], [0.25, 1], [0.75, 1], [0.75, 0.0]]), texture=texture)
    pose = world_T_cam_from_pose([-1.5, 0, 0], 0.0, 0.0, "z")
    frame = _renderer([wall], shading=Shading(ambient=1.0)).render(pose, K, H, W)
    row = H // 2
    columns = np.flatnonzero(frame.mask[row])
    rays = pixel_rays(H, W, K)[row, columns]
    # World y of each hit (camera x is world -y), hence u and the expected grey.
    y = -rays[:, 0] * 1.5
    # u = 0.5 + y / 4, texel coordinate x = 2u - 0.5 = (1 + y) / 2 between the two centres.
    expected = 240 * (1 + y) / 2
    np.testing.assert_allclose(frame.rgb[row, columns, 0], expected, atol=1.0)
    nearest = Renderer(SceneGeometry(SceneMesh((wall,), "test", "z")), "z", Shading(ambient=1.0), bilinear=False)
    steps = nearest.render(pose, K, H, W).rgb[row, columns, 0]
    assert set(np.unique(steps)) == {0, 240}


def test_shading_is_two_sided_lambert_plus_ambient():
    shading = Shading(sun_elevation_deg=10.0, sun_azimuth_deg=20.0, ambient=0.25)
    grey = np.full((2, 3), 200, np.uint8)
    wall = _quad([[0, -1, -1], [0, -1, 1], [0, 1, 1], [0, 1, -1]], face_colors=grey)  # normal -x
    renderer = _renderer([wall], shading=shading)
    for camera_x, seen_normal in ((-3.0, [-1.0, 0, 0]), (3.0, [1.0, 0, 0])):
        azimuth = 0.0 if camera_x < 0 else 180.0
        frame = renderer.render(world_T_cam_from_pose([camera_x, 0, 0], 0.0, azimuth, "z"), K, H, W)
        expected = 200 * _light(np.array(seen_normal), shading)
        assert frame.rgb[H // 2, W // 2, 0] == pytest.approx(expected, abs=1.0)
    # The sun (azimuth 20) lights the +x side; the -x side gets ambient only.
    assert _light(np.array([-1.0, 0, 0]), shading) == pytest.approx(0.25)


def test_supersampled_rgb_is_the_mean_of_the_subpixel_renders_and_depth_is_the_centre_ray():
    """A 2 x 2 supersampled pixel = the mean of four plain renders whose rays pass a quarter
    pixel off the centre (moving the principal point by -d moves every ray through +d);
    depth and mask stay those of the plain render."""
    cube = mesh_from_trimesh(trimesh.creation.box(extents=(1, 1, 1)), up_axis="z")
    texture = (np.random.default_rng(0).random((64, 64, 3)) * 255).astype(np.uint8)
    wall = _quad([[2, -3, -3], [2, 3, -3], [2, 3, 3], [2, -3, 3]], texture=texture,
                 uv=np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float))
    mesh = SceneMesh((cube.parts[0], wall), "test", "z")
    plain = Renderer(SceneGeometry(mesh), "z")
    super2 = Renderer(SceneGeometry(mesh), "z", supersample=2)
    world_T_cam = world_T_cam_from_pose([-3.0, 0.2, 0.1], 5.0, 3.0, "z")
    frame = super2.render(world_T_cam, K, H, W)
    centre = plain.render(world_T_cam, K, H, W)
    np.testing.assert_array_equal(frame.depth, centre.depth)
    np.testing.assert_array_equal(frame.mask, centre.mask)
    colours = []
    for dy in (-0.25, 0.25):
        for dx in (-0.25, 0.25):
            shifted = K.copy()
            shifted[0, 2] -= dx
            shifted[1, 2] -= dy
            # The float colour before rounding: undo the +0.5 rounding of each plain render
            # by rendering with the sky and shading of the same renderer.
            rays = pixel_rays(H, W, shifted).reshape(-1, 3)
            light = plain._face_light(world_T_cam[:3, 3])
            colours.append(plain._shade(world_T_cam, rays, light)[1])
    expected = np.clip(np.mean(colours, axis=0) + 0.5, 0, 255).astype(np.uint8).reshape(H, W, 3)
    np.testing.assert_array_equal(frame.rgb, expected)
    # Supersampling really averages: the textured wall differs from the centre-ray render.
    assert np.abs(frame.rgb.astype(int) - centre.rgb.astype(int)).mean() > 1.0
    with pytest.raises(ValueError, match="supersample"):
        Renderer(SceneGeometry(mesh), "z", supersample=0)
