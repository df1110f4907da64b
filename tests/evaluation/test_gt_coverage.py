import numpy as np
import pytest
import trimesh

from evaluation.config import CoverageConfig
from evaluation.coverage import (CoverageLengths, CoverageTracker, coverage_curve,
                                 visible_points)
from evaluation.metrics import auc, mean_std
from evaluation.surface_points import sample_surface_points, triangle_areas
from scenes.types import Box
from tests.evaluation.analytic import camera, cube_cameras, depth_map

CUBE = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
CUBE_BOX = Box(-np.ones(3), np.ones(3))


def lengths(variant="visibility", cover_distance=0.02):
    config = CoverageConfig(variant=variant, n_points=2000, sensor_range=2.0,
                            depth_tolerance=0.005, cover_distance=cover_distance)
    return CoverageLengths.from_config(config, CUBE_BOX.diagonal)


def inside_cube(points):
    return np.all(np.abs(points) < 1.0, axis=1)


@pytest.fixture(scope="module")
def cube_surface():
    return sample_surface_points(CUBE.triangles, CUBE_BOX.scaled(1.01), 3000, seed=3,
                                 inside=inside_cube)


@pytest.fixture(scope="module")
def cube_points(cube_surface):
    return cube_surface.points


@pytest.fixture(scope="module")
def cube_frames():
    K, height, width = camera(96, 96)
    poses = cube_cameras(distance=3.5)
    return K, poses, [depth_map(CUBE, pose, K, height, width) for pose in poses]


def test_surface_points_lie_on_the_cube_inside_the_box_and_are_uniform(cube_points):
    assert 2500 <= len(cube_points) <= 3000
    # every point on the surface: one coordinate at +-1, the others inside
    on_face = np.isclose(np.abs(cube_points), 1.0, atol=1e-9)
    assert np.all(on_face.any(axis=1))
    assert np.all(np.abs(cube_points) <= 1 + 1e-9)
    # equal area faces get equal shares (uniform density): 1/6 each within 2 %
    axis = np.argmax(np.abs(cube_points), axis=1)
    positive = cube_points[np.arange(len(cube_points)), axis] > 0
    shares = np.bincount(2 * axis + positive, minlength=6) / len(cube_points)
    assert len(shares) == 6
    assert np.all(np.abs(shares - 1 / 6) < 0.02)
    # thinning spreads points evenly: plain random sampling of the same count
    # gives a 5th percentile of ~0.12 and a mean of ~0.49 spacings (Poisson).
    from scipy.spatial import cKDTree
    nearest = cKDTree(cube_points).query(cube_points, k=2)[0][:, 1]
    spacing = np.sqrt(24.0 / len(cube_points))
    assert np.percentile(nearest, 5) > 0.3 * spacing
    assert nearest.mean() > 0.6 * spacing


def test_outward_normals_are_the_cube_face_normals(cube_surface):
    points, outward = cube_surface.points, cube_surface.outward
    axis = np.argmax(np.abs(points), axis=1)
    expected = np.zeros_like(points)
    expected[np.arange(len(points)), axis] = np.sign(points[np.arange(len(points)), axis])
    assert np.allclose(outward, expected)
    # without an inside test the side is unknown: zero normals
    plain = sample_surface_points(CUBE.triangles, CUBE_BOX.scaled(1.01), 500, seed=3)
    assert np.all(plain.outward == 0)


def test_faces_buried_in_another_part_are_not_surface_points():
    # two unit cubes overlapping by half: the union is a 1.5 x 1 x 1 box of area 8
    # (the cubes' faces have area 12; 4 of it lies inside the other cube)
    first = trimesh.creation.box(extents=(1, 1, 1))
    second = trimesh.creation.box(extents=(1, 1, 1)).apply_translation((0.5, 0, 0))
    triangles = np.concatenate([first.triangles, second.triangles])

    def inside_union(p):
        in_first = np.all(np.abs(p) < 0.5, axis=1)
        in_second = np.all(np.abs(p - [0.5, 0, 0]) < 0.5, axis=1)
        return in_first | in_second

    box = Box(np.array([-0.6, -0.6, -0.6]), np.array([1.1, 0.6, 0.6]))
    surface = sample_surface_points(triangles, box, 2000, seed=1, inside=inside_union)
    x = surface.points[:, 0]
    buried = (x > 0.0 + 1e-6) & (x < 0.5 - 1e-6) & (np.abs(surface.points[:, 1]) < 0.5 - 1e-6) \
        & (np.abs(surface.points[:, 2]) < 0.5 - 1e-6)
    assert not np.any(buried)
    # the end faces x = -0.5 and x = 1.0 (area 1 each) hold 1/8 of the points each
    assert np.isclose(x, -0.5).mean() == pytest.approx(0.125, abs=0.02)
    assert np.isclose(x, 1.0).mean() == pytest.approx(0.125, abs=0.02)


def test_surface_points_restricted_to_box_count_only_inner_area():
    box = Box(np.array([-1.1, -1.1, 0.0]), np.array([1.1, 1.1, 1.1]))
    points = sample_surface_points(CUBE.triangles, box, 2000, seed=0).points
    assert np.all(points[:, 2] >= 0)
    # inside the box: the top face (area 4) and the upper halves of the sides (4 x 2)
    top = np.isclose(points[:, 2], 1.0).mean()
    assert abs(top - 4 / 12) < 0.03


def test_surface_points_reject_a_box_without_surface():
    with pytest.raises(ValueError, match="no surface inside the scene box"):
        sample_surface_points(CUBE.triangles, Box(np.full(3, 5.0), np.full(3, 6.0)), 10, 0)


def test_triangle_area_closed_form():
    triangles = np.array([[[0, 0, 0], [2, 0, 0], [0, 3, 0]]], dtype=float)
    assert triangle_areas(triangles)[0] == pytest.approx(3.0)


def test_cube_seen_from_all_sides_is_covered(cube_points, cube_frames):
    K, poses, depths = cube_frames
    curve = coverage_curve(cube_points, depths, poses, K, lengths(), "visibility")
    assert curve[-1] > 0.99
    assert np.all(np.diff(curve) >= 0)


def test_cube_seen_from_one_side_covers_one_sixth(cube_points, cube_frames):
    K, poses, depths = cube_frames
    seen = visible_points(cube_points, depths[0], poses[0], K, lengths())
    assert seen.mean() == pytest.approx(1 / 6, abs=0.02)
    # the face that looks at the camera (x = -1, camera on -x), plus the thin
    # fringe of the side faces that the depth tolerance lets through
    assert np.all(cube_points[seen, 0] < -0.9)
    assert np.isclose(cube_points[seen, 0], -1.0).mean() > 0.9


def test_occluded_points_are_not_seen_and_range_cuts(cube_points, cube_frames):
    K, poses, depths = cube_frames
    far_face = np.isclose(cube_points[:, 0], 1.0)
    seen = visible_points(cube_points, depths[0], poses[0], K, lengths())
    assert not np.any(seen & far_face)
    short = CoverageLengths(sensor_range=2.0, depth_tolerance=0.0, cover_distance=0.1,
                            pixel_slack=1.0)
    # the front face is 2.5 away from the camera: beyond a range of 2.0 nothing is seen
    assert not np.any(visible_points(cube_points, depths[0], poses[0], K, short))


def test_back_faces_of_a_thin_wall_are_hidden_only_with_outward_normals():
    # a wall 0.004 thick, thinner than the depth tolerance (0.005 x diagonal 3.46)
    wall = trimesh.creation.box(extents=(0.004, 2.0, 2.0))
    box = Box(np.array([-0.01, -1.01, -1.01]), np.array([0.01, 1.01, 1.01]))

    def inside_wall(p):
        return np.all(np.abs(p) < [0.002, 1.0, 1.0], axis=1)

    surface = sample_surface_points(wall.triangles, box, 2000, 0, inside=inside_wall)
    K, height, width = camera(96, 96)
    world_T_cam = cube_cameras(distance=3.5)[0]  # on -x, looking at the x = -0.002 face
    depth = depth_map(wall, world_T_cam, K, height, width)
    big_faces = np.abs(np.abs(surface.points[:, 0]) - 0.002) < 1e-9
    front = big_faces & (surface.points[:, 0] < 0)
    back = big_faces & (surface.points[:, 0] > 0)
    culled = visible_points(surface.points, depth, world_T_cam, K, lengths(), surface.outward)
    assert culled[front].mean() > 0.97 and not culled[back].any()
    # the depth test alone cannot tell the two faces of so thin a wall apart
    lenient = visible_points(surface.points, depth, world_T_cam, K, lengths())
    assert lenient[back].mean() > 0.9


def test_both_variants_agree_on_the_cube(cube_points, cube_frames):
    K, poses, depths = cube_frames
    visibility = coverage_curve(cube_points, depths, poses, K, lengths(), "visibility")
    backprojection = coverage_curve(cube_points, depths, poses, K,
                                    lengths("backprojection", 0.02), "backprojection")
    assert np.max(np.abs(visibility - backprojection)) < 0.03
    assert backprojection[0] == pytest.approx(1 / 6, abs=0.03)


def test_tracker_gain_matches_add_and_does_not_change_state(cube_points, cube_frames):
    K, poses, depths = cube_frames
    tracker = CoverageTracker(cube_points, K, lengths(), "visibility")
    with pytest.raises(ValueError, match="outward normals"):
        CoverageTracker(cube_points, K, lengths(), "visibility", np.zeros((3, 3)))
    tracker.add(depths[0], poses[0])
    before = tracker.covered.copy()
    gain = tracker.gain(depths[1], poses[1])
    assert np.array_equal(before, tracker.covered)
    assert gain == pytest.approx(len(cube_points) / 6, rel=0.15)
    # seeing the same face twice gains nothing
    assert tracker.gain(depths[0], poses[0]) == 0
    after = tracker.add(depths[1], poses[1])
    assert after == pytest.approx((before.sum() + gain) / len(cube_points))


def test_auc_of_a_known_curve():
    # linear ramp 0 -> 1 over 101 poses: mean 0.5 exactly; step curve: known mean
    assert auc(np.linspace(0.0, 1.0, 101)) == pytest.approx(0.5)
    curve = np.concatenate([np.full(51, 0.2), np.full(50, 0.8)])
    assert auc(curve) == pytest.approx((51 * 0.2 + 50 * 0.8) / 101)
    with pytest.raises(ValueError):
        auc(np.array([0.2, 1.5]))
    with pytest.raises(ValueError):
        auc(np.array([]))
    assert mean_std([0.2, 0.4]) == pytest.approx((0.3, 0.1))
