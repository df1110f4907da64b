"""Recompute a trajectory's coverage from the mesh and the poses alone.

    python -m evaluation.recompute RUN/trajectories/<file>.json [--points N] [--mesh PATH]

An independent check of the evaluation: it shares no coverage code with
evaluation/coverage.py nor the scenes renderer. It rebuilds the mesh from the
scene settings recorded in the file (or reads ``--mesh``), samples its own
surface points (trimesh's even sampling, another seed), and decides
visibility per point by casting a ray from the camera centre to the point on
trimesh's ray intersector (hidden when anything is hit nearer than the point),
instead of looking the point up in a rendered depth map. The ``backprojection`` variant renders its own depth maps by
casting pixel rays. Both agree with the recorded curve up to sampling noise
and pixel discretisation (about 0.01).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

TRAJECTORY_FORMAT = "macarons-trajectory/1"
# A point on the surface is hit by its own ray at its distance up to float
# error; anything nearer than this fraction of the box diagonal occludes it
# (so the back face of a thin wall is hidden, as it physically is).
RAY_TOLERANCE = 1e-4


def read_record(path) -> dict:
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise SystemExit(f"{path}: not a readable trajectory file ({error})")
    if record.get("format") != TRAJECTORY_FORMAT:
        raise SystemExit(f"{path}: format {record.get('format')!r} is not {TRAJECTORY_FORMAT!r}")
    return record


def scene_triangles(record: dict, mesh_path: str | None = None):
    """(object triangles (F, 3, 3), every triangle incl. ground (G, 3, 3),
    inside test or None).

    From --mesh: the file's geometry with no ground and no inside test.
    Otherwise the scene is rebuilt from the recorded scene and camera
    settings with the scenes room's loader (geometry and its inside test
    only: its renderer is not used here).
    """
    if mesh_path is not None:
        loaded = trimesh.load(mesh_path, force="mesh", process=False)
        triangles = np.asarray(loaded.triangles, dtype=np.float64)
        return triangles, triangles, None
    from scenes.config import CameraConfig, SceneConfig
    from scenes.scene import build_scene, scene_mesh_for

    scene_entry = record["scene"]
    if "config_settings" not in scene_entry:
        raise SystemExit("the trajectory file records no scene settings; pass --mesh PATH")
    settings = dict(scene_entry["config_settings"])
    for key in ("box", "elevations_deg"):
        if settings.get(key) is not None:
            settings[key] = tuple(settings[key])
    scene_config = SceneConfig(**settings)
    camera = CameraConfig(**scene_entry["camera_settings"])
    scene = build_scene(scene_mesh_for(scene_config), scene_config, camera, scene_config.name)
    return scene.surface_triangles(False), scene.surface_triangles(True), scene.inside


def even_points(triangles: np.ndarray, box_min, box_max, n_points: int, seed: int,
                inside=None) -> np.ndarray:
    """About n_points evenly spread on the triangles inside the box (trimesh
    sampling); with an inside test, points with solid on both sides (faces
    buried in other parts) are dropped."""
    mesh = trimesh.Trimesh(vertices=triangles.reshape(-1, 3),
                           faces=np.arange(3 * len(triangles)).reshape(-1, 3), process=False)
    points, faces = trimesh.sample.sample_surface_even(mesh, 3 * n_points, seed=seed)
    keep = np.all((points >= box_min) & (points <= box_max), axis=1)
    points, faces = points[keep], faces[keep]
    if inside is not None and len(points):
        probe = 1e-3 * float(np.linalg.norm(np.asarray(box_max) - box_min))
        normals = mesh.face_normals[faces]
        buried = inside(points + probe * normals) & inside(points - probe * normals)
        points = points[~buried]
    rng = np.random.default_rng(seed)
    return points[rng.permutation(len(points))[:n_points]]


def _camera_frame(world_T_cam: np.ndarray, points: np.ndarray):
    rotation = world_T_cam[:3, :3]
    centre = world_T_cam[:3, 3]
    return (points - centre) @ rotation, centre


def visible_by_ray(points, world_T_cam, K, height, width, sensor_range, tolerance, intersector):
    """(N,) bool: in the image, 0 < z <= range, and the first surface hit on the
    ray from the camera centre towards the point is not nearer than the point."""
    local, centre = _camera_frame(world_T_cam, points)
    z = local[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * local[:, 0] / z + K[0, 2]
        v = K[1, 1] * local[:, 1] / z + K[1, 2]
    candidate = (z > 0) & (z <= sensor_range) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    index = np.flatnonzero(candidate)
    visible = np.zeros(len(points), dtype=bool)
    if len(index) == 0:
        return visible
    offsets = points[index] - centre
    distance = np.linalg.norm(offsets, axis=1)
    directions = offsets / distance[:, None]
    origins = np.repeat(centre[None], len(index), axis=0)
    locations, ray_index, _ = intersector.intersects_location(origins, directions,
                                                              multiple_hits=False)
    first_hit = np.full(len(index), np.inf)
    first_hit[ray_index] = np.linalg.norm(locations - centre, axis=1)
    visible[index] = first_hit >= distance - tolerance
    return visible


def ray_cast_depth(world_T_cam, K, height, width, intersector) -> np.ndarray:
    """(H, W) z-depth through pixel centres, 0 where nothing is hit."""
    cols, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    local = np.stack([(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1],
                      np.ones_like(cols)], axis=-1).reshape(-1, 3)
    directions = local @ world_T_cam[:3, :3].T
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    origins = np.repeat(world_T_cam[None, :3, 3], len(directions), axis=0)
    locations, ray_index, _ = intersector.intersects_location(origins, directions,
                                                              multiple_hits=False)
    depth = np.zeros(len(directions))
    depth[ray_index] = (locations - world_T_cam[:3, 3]) @ world_T_cam[:3, 2]
    return depth.reshape(height, width)


def covered_by_backprojection(points, world_T_cam, K, height, width, sensor_range,
                              radius, intersector):
    depth = ray_cast_depth(world_T_cam, K, height, width, intersector)
    rows, cols = np.nonzero((depth > 0) & (depth <= sensor_range))
    if len(rows) == 0:
        return np.zeros(len(points), dtype=bool)
    local = np.stack([(cols + 0.5 - K[0, 2]) / K[0, 0], (rows + 0.5 - K[1, 2]) / K[1, 1],
                      np.ones(len(rows))], axis=-1) * depth[rows, cols][:, None]
    cloud = local @ world_T_cam[:3, :3].T + world_T_cam[:3, 3]
    nearest, _ = cKDTree(cloud).query(points, distance_upper_bound=radius)
    return np.isfinite(nearest)


def recompute_coverage(record: dict, n_points: int | None = None, seed: int = 12345,
                       mesh_path: str | None = None) -> np.ndarray:
    """Coverage (P,) after each pose frame of a trajectory record."""
    protocol = record["coverage_protocol"]
    image = record["image"]
    K = np.asarray(image["K"], dtype=np.float64)
    height, width = int(image["height"]), int(image["width"])
    box = record["scene"]["box"]
    tolerance = RAY_TOLERANCE * float(protocol["box_diagonal"])
    objects, everything, inside = scene_triangles(record, mesh_path)
    points = even_points(objects, np.asarray(box["minimum"]), np.asarray(box["maximum"]),
                         n_points or int(protocol["n_points"]), seed, inside)
    if len(points) == 0:
        raise SystemExit("no surface points inside the recorded scene box")
    solid = trimesh.Trimesh(vertices=everything.reshape(-1, 3),
                            faces=np.arange(3 * len(everything)).reshape(-1, 3), process=False)
    intersector = solid.ray
    covered = np.zeros(len(points), dtype=bool)
    curve = []
    for frame in record["frames"]:
        if frame["kind"] != "pose":
            continue
        world_T_cam = np.asarray(frame["world_T_cam"], dtype=np.float64)
        todo = np.flatnonzero(~covered)
        if protocol["variant"] == "visibility":
            seen = visible_by_ray(points[todo], world_T_cam, K, height, width,
                                  protocol["sensor_range"], tolerance, intersector)
        else:
            seen = covered_by_backprojection(points[todo], world_T_cam, K, height, width,
                                             protocol["sensor_range"],
                                             protocol["cover_distance"], intersector)
        covered[todo[seen]] = True
        curve.append(covered.mean())
    return np.asarray(curve)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1].strip())
    parser.add_argument("trajectory", help="a trajectory JSON file written by task=evaluate")
    parser.add_argument("--points", type=int, default=None,
                        help="surface points to sample (default: the recorded count)")
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--mesh", default=None, help="read this mesh file instead")
    args = parser.parse_args(argv)
    record = read_record(args.trajectory)
    recomputed = recompute_coverage(record, args.points, args.seed, args.mesh)
    recorded = np.asarray(record["coverage"], dtype=np.float64)
    difference = np.abs(recomputed - recorded)
    print(f"poses {len(recorded)}  recorded AUC {recorded.mean():.4f}  "
          f"recomputed AUC {recomputed.mean():.4f}  max |difference| {difference.max():.4f}")
    for step in np.unique(np.linspace(0, len(recorded) - 1, 6).astype(int)):
        print(f"  pose {step:3d}: recorded {recorded[step]:.4f}  recomputed {recomputed[step]:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
