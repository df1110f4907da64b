"""The map's reconstruction quality: the scores against brute force on a box (its distance field is
closed form), a cloud shifted by 2 tau scores 0, the incremental tracker equals the one-shot scores,
colours are the pixels the points came from, and a learned trajectory measures the planner's own S_t."""

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from evaluation.map_tracker import MapQuality, MapSettings, sample_stride
from evaluation.reconstruction_quality import (distances_to_cloud, distances_to_surface, fscore, quality,
                                               reported_taus, surface_mesh, tau_key)
from evaluation.surface_map import SurfaceMap, pixel_colours
from scenes.camera import back_project, intrinsics, world_T_cam_from_pose
from scenes.types import Box

HALF = np.array([1.0, 0.6, 0.4])       # the box's half extents


def box_triangles() -> np.ndarray:
    return trimesh.creation.box(extents=2 * HALF).triangles


def box_distance(points: np.ndarray) -> np.ndarray:
    """Closed-form distance to the surface of the axis-aligned box centred on the origin."""
    q = np.abs(points) - HALF
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + np.abs(inside)


def on_box(n: int, rng) -> np.ndarray:
    """Points on the box's faces (not uniform by area: enough for the tests)."""
    points = rng.uniform(-HALF, HALF, size=(n, 3))
    axis = rng.integers(0, 3, n)
    points[np.arange(n), axis] = np.where(rng.random(n) < 0.5, -1.0, 1.0) * HALF[axis]
    return points, axis


def test_distances_equal_the_closed_form_and_brute_force():
    rng = np.random.default_rng(0)
    cloud = rng.uniform(-1.5 * HALF, 1.5 * HALF, size=(400, 3))
    assert np.allclose(distances_to_surface(cloud, surface_mesh(box_triangles())), box_distance(cloud), atol=1e-9)
    truth, _ = on_box(300, rng)
    brute = np.linalg.norm(truth[:, None] - cloud[None], axis=2).min(axis=1)
    assert np.allclose(distances_to_cloud(truth, cloud), brute)
    assert np.all(np.isinf(distances_to_cloud(truth, np.zeros((0, 3)))))


def test_scores_against_brute_force():
    rng = np.random.default_rng(1)
    truth, _ = on_box(500, rng)
    cloud = truth[:300] + rng.normal(scale=0.02, size=(300, 3))
    diagonal = float(np.linalg.norm(2 * HALF))
    to_surface = distances_to_surface(cloud, surface_mesh(box_triangles())) / diagonal
    to_cloud = distances_to_cloud(truth, cloud) / diagonal
    scores = quality(to_surface, to_cloud, reported_taus(0.005))
    brute_surface = box_distance(cloud) / diagonal
    brute_cloud = np.linalg.norm(truth[:, None] - cloud[None], axis=2).min(axis=1) / diagonal
    for tau in (0.005, 0.01, 0.02):
        p, r = np.mean(brute_surface <= tau), np.mean(brute_cloud <= tau)
        assert scores["precision"][tau_key(tau)] == pytest.approx(p)
        assert scores["recall"][tau_key(tau)] == pytest.approx(r)
        assert scores["fscore"][tau_key(tau)] == pytest.approx(2 * p * r / (p + r))
    assert 0 < scores["precision"]["0.5%"] < scores["precision"]["2%"] <= 1      # the thresholds matter
    assert scores["accuracy"] == pytest.approx(brute_surface.mean())
    assert scores["completeness"] == pytest.approx(brute_cloud.mean())
    assert scores["chamfer"] == pytest.approx(0.5 * (brute_surface.mean() + brute_cloud.mean()))


def test_a_cloud_shifted_by_two_tau_scores_zero():
    rng = np.random.default_rng(2)
    truth, axis = on_box(2000, rng)
    tau = 0.005
    diagonal = float(np.linalg.norm(2 * HALF))
    outward = np.zeros_like(truth)
    outward[np.arange(len(truth)), axis] = np.sign(truth[np.arange(len(truth)), axis])
    shifted = truth + 2 * tau * diagonal * outward
    scores = quality(distances_to_surface(shifted, surface_mesh(box_triangles())) / diagonal,
                     distances_to_cloud(truth, shifted) / diagonal, (tau,))
    assert scores["precision"]["0.5%"] == 0.0 and scores["recall"]["0.5%"] == 0.0
    assert scores["fscore"]["0.5%"] == 0.0
    assert scores["accuracy"] == pytest.approx(2 * tau)
    exact = quality(distances_to_surface(truth, surface_mesh(box_triangles())) / diagonal,
                    distances_to_cloud(truth, truth) / diagonal, (tau,))
    assert exact["fscore"]["0.5%"] == 1.0 and exact["chamfer"] == pytest.approx(0.0, abs=1e-12)


def test_reported_thresholds_and_undefined_scores():
    assert reported_taus(0.005) == (0.005, 0.01, 0.02)
    assert reported_taus(0.01) == (0.01, 0.02)
    assert fscore(None, 0.0) == 0.0 and fscore(None, 0.5) is None and fscore(0.5, 0.5) == 0.5
    empty = quality(np.zeros(0), np.full(4, np.inf), (0.005,))
    assert empty["precision"]["0.5%"] is None and empty["recall"]["0.5%"] == 0.0
    assert empty["fscore"]["0.5%"] == 0.0 and empty["chamfer"] is None


def box_scene():
    """What MapQuality reads of a Scene: the box mesh as its faces (no ground), its box."""
    triangles = box_triangles()
    return SimpleNamespace(geometry=object(), box=Box(-1.2 * HALF, 1.2 * HALF), K=intrinsics(24, 32),
                           surface_triangles=lambda include_ground=False: triangles)


def perceived(points: np.ndarray, scale: float):
    """A Perceived-like record of normalised points whose colour does not matter here."""
    return SimpleNamespace(points=(points / scale).astype(np.float32), world_T_cam=np.eye(4),
                           rgb=np.zeros((24, 32, 3), dtype=np.uint8))


@pytest.mark.parametrize("capacity", [None, 1000])
def test_the_tracker_grows_to_the_one_shot_scores(capacity):
    scene = box_scene()
    scale = scene.box.diagonal
    rng = np.random.default_rng(3)
    truth, _ = on_box(400, rng)
    cloud = on_box(900, rng)[0] + rng.normal(scale=0.01, size=(900, 3))
    settings = MapSettings(tau=0.005, sample_points=200)
    surface = SurfaceMap(scale, scene.K)
    tracker = MapQuality(scene, truth, settings, capacity)
    for chunk in np.array_split(cloud, 7):
        surface.add([perceived(chunk, scale)])
        measured = tracker.measure(surface)
    stride = sample_stride(capacity, 200)
    assert stride == (1 if capacity is None else 5)
    rows = np.asarray(surface.world_points(), dtype=np.float64)
    expected = quality(box_distance(rows[::stride]) / scale, distances_to_cloud(truth, rows) / scale,
                       reported_taus(0.005))
    assert measured["points"] == 900 and measured["sampled"] == len(rows[::stride])
    for name in ("precision", "recall", "fscore"):
        for key, value in expected[name].items():
            assert measured[name][key] == pytest.approx(value, abs=1e-6)
    assert measured["accuracy"] == pytest.approx(expected["accuracy"], rel=1e-5)
    assert measured["completeness"] == pytest.approx(expected["completeness"], rel=1e-5)


def test_a_point_takes_the_colour_of_its_pixel():
    height, width = 24, 32
    K = intrinsics(height, width)
    world_T_cam = world_T_cam_from_pose(np.array([0.3, -2.0, 0.5]), -10.0, 80.0, "z")
    rng = np.random.default_rng(4)
    depth = rng.uniform(1.0, 3.0, size=(height, width))
    rgb = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    points = back_project(depth, world_T_cam, K).astype(np.float32)
    assert np.array_equal(pixel_colours(points, world_T_cam, K, rgb), rgb.reshape(-1, 3))
    surface = SurfaceMap(2.0, K, capacity=100)
    surface.add([SimpleNamespace(points=points / 2.0, world_T_cam=_normalised(world_T_cam, 2.0), rgb=rgb)] * 2)
    assert surface.count == 100 and np.array_equal(surface.colours, rgb.reshape(-1, 3)[:100])
    assert surface.frames_seen == 2 and np.all(surface.frame == 0)
    np.testing.assert_allclose(surface.depth, depth.reshape(-1)[:100] / 2.0, rtol=1e-5)      # z in its frame


def test_depth_colours_are_black_where_undefined():
    from evaluation.flight_video import depth_colours

    colours = depth_colours(np.array([[np.nan, 0.0, 0.5, 1.0, 1.5]]), 1.0)
    assert np.all(colours[0, [0, 1, 4]] == 0)
    assert colours[0, 2].any() and not np.array_equal(colours[0, 2], colours[0, 3])


def _normalised(world_T_cam, scale):
    pose = np.array(world_T_cam, dtype=np.float64)
    pose[:3, 3] /= scale
    return pose
