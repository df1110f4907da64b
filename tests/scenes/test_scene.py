"""Scene settings: boxes, pose validity, start poses, unit independence, inside()."""

import json

import numpy as np
import pytest
import trimesh

from scenes.camera import AXES, back_project
from scenes.config import CameraConfig, SceneConfig
from scenes.loading import mesh_from_trimesh
from scenes.mesh import SceneMesh
from scenes.procedural import generate
from scenes.scene import build_scene

CAMERA = CameraConfig(height=36, width=64, fov_deg=60.0, grid_poses=1500)


@pytest.fixture(scope="module")
def castle():
    config = SceneConfig.from_dict({"family": "castle", "seed": 3})
    return build_scene(generate("castle", 3), config, CAMERA)


def _cube_scene(**settings):
    config = SceneConfig.from_dict({"path": "cube.obj", "up_axis": "z", "ground": False, **settings})
    return build_scene(mesh_from_trimesh(trimesh.creation.box(extents=(2, 2, 2)), up_axis="z"), config, CAMERA)


def test_cube_scene_boxes_and_grid_follow_the_settings():
    scene = _cube_scene()
    np.testing.assert_allclose(scene.box.minimum, [-1, -1, -1])
    np.testing.assert_allclose(scene.box.maximum, [1, 1, 1])
    config = scene.config
    margin = config.camera_box_margin * 2.0
    np.testing.assert_allclose(scene.camera_box.minimum, [-1 - margin, -1 - margin, -1 - config.camera_box_top * 2])
    np.testing.assert_allclose(scene.camera_box.maximum, [1 + margin, 1 + margin, 1 + config.camera_box_top * 2])
    grid = scene.pose_grid
    assert grid.shape[3:] == (5, 10)
    assert 0.6 * 1500 < grid.n_poses < 1.5 * 1500
    for axis in range(3):
        np.testing.assert_allclose(grid.axis_positions[axis][[0, -1]],
                                   [scene.camera_box.minimum[axis], scene.camera_box.maximum[axis]])
    np.testing.assert_allclose(scene.K[0, 0], 0.5 * 36 / np.tan(np.radians(30)))
    assert scene.surface_triangles().shape == (12, 3, 3)


def test_invalid_poses_are_exactly_those_inside_or_too_close(castle):
    grid = castle.pose_grid
    positions = grid.position(np.arange(0, grid.n_poses, grid.shape[3] * grid.shape[4]))
    valid = grid.valid[:: grid.shape[3] * grid.shape[4]]
    # Independent reference: per closed component, trimesh's own containment and distance.
    triangles = castle.surface_triangles()
    mesh = trimesh.Trimesh(vertices=triangles.reshape(-1, 3), faces=np.arange(3 * len(triangles)).reshape(-1, 3))
    mesh.merge_vertices()
    inside = np.zeros(len(positions), bool)
    for component in mesh.split(only_watertight=True):
        inside |= component.contains(positions)
    _, distance, _ = trimesh.proximity.closest_point(mesh, positions)
    expected = ~inside & (distance >= castle.config.clearance * castle.box.diagonal)
    np.testing.assert_array_equal(valid, expected)
    assert 0.5 < valid.mean() < 1.0
    # Every orientation of a position shares its validity.
    assert np.all(grid.valid.reshape(-1, grid.shape[3] * grid.shape[4]).std(axis=1) == 0)


def test_start_poses_see_the_scene(castle):
    assert len(castle.start_poses) == castle.config.n_start_poses
    assert len(set(castle.start_poses.tolist())) == len(castle.start_poses)
    up = AXES[castle.mesh.up_axis]
    for pose in castle.start_poses:
        assert castle.pose_grid.valid[pose] and len(castle.neighbours(int(pose))) > 0
        frame = castle.render_pose(int(pose))
        points = back_project(frame.depth, frame.world_T_cam, castle.K, frame.mask)
        # Pixels on the buildings (above the ground plane), from the full-size render.
        above_ground = points[:, up] > castle.box.minimum[up] + 1e-3 * castle.box.extent[up]
        assert above_ground.sum() / frame.mask.size > 0.5 * castle.config.start_min_fraction
    again = build_scene(generate("castle", 3), castle.config, CAMERA)
    np.testing.assert_array_equal(again.start_poses, castle.start_poses)


def test_nothing_depends_on_units(castle):
    scale = 1000.0
    scaled = generate("castle", 3)
    transform = np.diag([scale, scale, scale, 1.0])
    scaled = SceneMesh(tuple(p.transformed(transform) for p in scaled.parts), "scaled", "z")
    big = build_scene(scaled, castle.config, CAMERA)
    assert big.pose_grid.shape == castle.pose_grid.shape
    np.testing.assert_array_equal(big.pose_grid.valid, castle.pose_grid.valid)
    np.testing.assert_array_equal(big.start_poses, castle.start_poses)
    np.testing.assert_allclose(big.box.minimum, scale * castle.box.minimum, rtol=1e-9)
    for small_axis, big_axis in zip(castle.pose_grid.axis_positions, big.pose_grid.axis_positions):
        np.testing.assert_allclose(big_axis, scale * small_axis, rtol=1e-9, atol=1e-9)
    pose = int(castle.start_poses[0])
    small_frame, big_frame = castle.render_pose(pose), big.render_pose(pose)
    np.testing.assert_array_equal(small_frame.mask, big_frame.mask)
    np.testing.assert_allclose(big_frame.depth, scale * small_frame.depth, rtol=1e-4)


def test_inside_is_the_union_of_closed_parts_and_votes_for_open_ones():
    first = trimesh.creation.box(extents=(2, 2, 2))
    second = trimesh.creation.box(extents=(2, 2, 2))
    second.apply_translation([1, 0, 0])  # overlaps the first: union is x in [-1, 2]
    union = trimesh.util.concatenate([first, second])
    open_box = trimesh.creation.box(extents=(2, 2, 2))
    open_box.apply_translation([0, 5, 0])
    open_box.update_faces(open_box.face_normals[:, 2] > -0.5)  # remove the floor: not watertight
    scene_mesh = mesh_from_trimesh(trimesh.Scene([union, open_box]), up_axis="z")
    config = SceneConfig.from_dict({"path": "x.glb", "up_axis": "z", "ground": False, "clearance": 0.0})
    scene = build_scene(scene_mesh, config, CAMERA)
    rng = np.random.default_rng(0)
    points = rng.uniform([-2, -2, -2], [3, 7, 2], size=(3000, 3))
    expected = ((np.abs(points[:, 1]) < 1) & (points[:, 0] > -1) & (points[:, 0] < 2) & (np.abs(points[:, 2]) < 1)) | \
               ((np.abs(points[:, 1] - 5) < 1) & (np.abs(points[:, 0]) < 1) & (np.abs(points[:, 2]) < 1))
    boundary = np.minimum.reduce([np.abs(np.abs(points[:, 2]) - 1), np.abs(np.abs(points[:, 1] - 5) - 1),
                                  np.abs(np.abs(points[:, 1]) - 1), np.abs(points[:, 0] + 1), np.abs(points[:, 0] - 2),
                                  np.abs(np.abs(points[:, 0]) - 1)]) < 1e-6
    # Below an open box's missing floor rays enter it from outside: the vote
    # cannot tell (documented); real assets stand on the ground there.
    under_open = (np.abs(points[:, 1] - 5) < 1) & (np.abs(points[:, 0]) < 1) & (points[:, 2] < -1)
    keep = ~boundary & ~under_open
    np.testing.assert_array_equal(scene.inside(points)[keep], expected[keep])
    assert expected[keep].sum() > 300


def test_description_is_json_ready_and_complete(castle):
    description = json.loads(json.dumps(castle.description()))
    assert description["source"] == "procedural:castle:3"
    assert description["up_axis"] == "z"
    assert description["pose_grid"]["shape"] == list(castle.pose_grid.shape)
    assert description["image"]["height"] == 36 and description["image"]["fov_deg"] == 60.0
    assert np.allclose(description["file_T_world"], np.eye(4))
    assert "OpenCV" in description["convention"]
    assert description["start_poses"] == castle.start_poses.tolist()


def test_ground_plane_is_separate_and_below_the_box(castle):
    ground = [p for p in castle.mesh.parts if p.is_ground]
    assert len(ground) == 1 and ground[0].appearance == "texture"
    with_ground = castle.surface_triangles(include_ground=True)
    assert len(with_ground) == len(castle.surface_triangles()) + 2
    assert np.all(ground[0].vertices[:, 2] < castle.box.minimum[2])
    # The ground is not part of the box (bounds of the buildings).
    minimum, maximum = castle.mesh.bounds()
    np.testing.assert_allclose(castle.box.minimum, minimum)
    np.testing.assert_allclose(castle.box.maximum, maximum)


@pytest.mark.parametrize("family", ["castle", "temple", "village"])
def test_procedural_families_are_closed_textured_seeded_and_modest(family):
    from scenes.raycast import is_closed

    mesh = generate(family, 5)
    again = generate(family, 5)
    other = generate(family, 6)
    assert mesh.source == f"procedural:{family}:5" and mesh.up_axis == "z"
    assert 300 < mesh.n_faces < 30_000
    assert len(mesh.parts) >= 3
    for part, twin in zip(mesh.parts, again.parts):
        np.testing.assert_array_equal(part.vertices, twin.vertices)
        np.testing.assert_array_equal(part.texture, twin.texture)
        assert part.appearance == "texture" and is_closed(part.vertices, part.faces), part.name
        # Rich texture: strong contrast at the texel scale and across the image.
        grey = part.texture.astype(float).mean(axis=2)
        assert grey.std() > 8.0, part.name
        assert np.abs(np.diff(grey, axis=1)).mean() > 1.0, part.name
    assert not np.allclose(np.concatenate(mesh.bounds()), np.concatenate(other.bounds()))


def test_scene_pickles_for_other_processes(castle):
    import pickle

    copy = pickle.loads(pickle.dumps(castle))
    pose = int(castle.start_poses[1])
    original, rebuilt = castle.render_pose(pose), copy.render_pose(pose)
    np.testing.assert_array_equal(original.rgb, rebuilt.rgb)
    np.testing.assert_array_equal(original.depth, rebuilt.depth)
    points = castle.box.centre + 0.3 * castle.box.extent * np.random.default_rng(1).uniform(-1, 1, (200, 3))
    np.testing.assert_array_equal(copy.inside(points), castle.inside(points))


def test_flat_plane_scene_gets_a_padded_box_and_room_above():
    plane = trimesh.Trimesh(vertices=[[-5, -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]], faces=[[0, 1, 2], [0, 2, 3]])
    config = SceneConfig.from_dict({"path": "plane", "up_axis": "z", "ground": False})
    scene = build_scene(mesh_from_trimesh(plane), config, CAMERA)
    np.testing.assert_allclose(scene.box.extent, [10, 10, 0.1])  # padded by 0.5% of the extent each side
    # Height counted as a quarter of the width (2.5): top at 0.05 + 0.4 * 2.5.
    assert scene.camera_box.maximum[2] == pytest.approx(0.05 + config.camera_box_top * 2.5)
    for pose in scene.start_poses:
        frame = scene.render_pose(int(pose))
        points = back_project(frame.depth, frame.world_T_cam, scene.K, frame.mask)
        np.testing.assert_allclose(points[:, 2], 0.0, atol=1e-4)


def test_far_from_the_origin_renders_like_at_the_origin(castle):
    # Geo-referenced files (UTM-like coordinates) must keep float32 ray casting precise.
    offset = np.array([5.0e5, 4.0e6, 120.0])
    transform = np.eye(4)
    transform[:3, 3] = offset
    moved = generate("castle", 3)
    moved = SceneMesh(tuple(p.transformed(transform) for p in moved.parts), "moved", "z")
    far = build_scene(moved, castle.config, CAMERA)
    np.testing.assert_array_equal(far.pose_grid.valid, castle.pose_grid.valid)
    pose = int(castle.start_poses[0])
    near_frame, far_frame = castle.render_pose(pose), far.render_pose(pose)
    np.testing.assert_allclose(far.pose_grid.position(pose), castle.pose_grid.position(pose) + offset)
    agree = near_frame.mask & far_frame.mask
    assert agree.sum() > 0.98 * near_frame.mask.sum()
    np.testing.assert_allclose(far_frame.depth[agree], near_frame.depth[agree], rtol=1e-4)
