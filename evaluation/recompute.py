"""Recompute a trajectory's coverage from the mesh and the poses alone.

    python -m evaluation.recompute RUN/trajectories/<file>.json [--points N]
        [--mesh PATH] [--method depth|ray]

An independent check of the evaluation: it shares no code with
evaluation/coverage.py, evaluation/surface_points.py or the scenes renderer.
It rebuilds the mesh from the scene settings recorded in the file (or reads
``--mesh``), samples its own surface points (trimesh's even sampling, another
seed; buried faces dropped and outward sides found with the scene's inside
test), ray-casts its own depth maps of the pose frames with trimesh and
applies the recorded protocol to them (``--method depth``, the default), or
asks whether the exact ray to each point is free (``--method ray``: an ideal
sensor without pixels, which reads lower on detailed meshes). The
``backprojection`` variant back-projects the depth maps rendered here.
Agreement with the recorded curve is within sampling noise and float
differences (about 0.01 - 0.03).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from evaluation.trajectory_file import TrajectoryFileError, read_trajectory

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
                inside=None):
    """About n_points (M, 3) evenly spread on the triangles inside the box
    (trimesh sampling) and their outward normals (M, 3). With an inside test,
    points with solid on both sides (faces buried in other parts) are
    dropped, and the outward side is the one without solid; normals are
    zero without the test or on open sheets."""
    mesh = trimesh.Trimesh(vertices=triangles.reshape(-1, 3),
                           faces=np.arange(3 * len(triangles)).reshape(-1, 3), process=False)
    points, faces = trimesh.sample.sample_surface_even(mesh, 3 * n_points, seed=seed)
    keep = np.all((points >= box_min) & (points <= box_max), axis=1)
    points, faces = points[keep], faces[keep]
    outward = np.zeros_like(points)
    if inside is not None and len(points):
        probe = 1e-3 * float(np.linalg.norm(np.asarray(box_max) - box_min))
        normals = mesh.face_normals[faces]
        ahead = inside(points + probe * normals)
        behind = inside(points - probe * normals)
        # solid on both sides: buried; on one side: the other side is outward
        side = np.where(behind & ~ahead, 1.0, np.where(ahead & ~behind, -1.0, 0.0))
        keep = ~(ahead & behind)
        points, outward = points[keep], (side[:, None] * normals)[keep]
    order = np.random.default_rng(seed).permutation(len(points))[:n_points]
    return points[order], outward[order]


def _camera_frame(world_T_cam: np.ndarray, points: np.ndarray):
    rotation = world_T_cam[:3, :3]
    centre = world_T_cam[:3, 3]
    return (points - centre) @ rotation, centre


def _in_image(points, world_T_cam, K, height, width, sensor_range, outward=None):
    """Pixel coordinates (u, v) and z of each point, and which project into the image
    within 0 < z <= range (facing the camera, when outward normals are given)."""
    local, centre = _camera_frame(world_T_cam, points)
    z = local[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * local[:, 0] / z + K[0, 2]
        v = K[1, 1] * local[:, 1] / z + K[1, 2]
    ok = (z > 0) & (z <= sensor_range) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    if outward is not None:
        ok &= np.sum(outward * (centre - points), axis=1) >= 0
    return u, v, z, ok


def visible_by_ray(points, world_T_cam, K, height, width, sensor_range, tolerance, intersector,
                   outward=None):
    """(N,) bool: in the image, 0 < z <= range, facing the camera (when outward
    normals are given), and the first surface hit on the ray from the camera
    centre towards the point is at most ``tolerance`` nearer than the point."""
    u, v, z, candidate = _in_image(points, world_T_cam, K, height, width, sensor_range, outward)
    centre = world_T_cam[:3, 3]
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


def slope_per_pixel(depth: np.ndarray) -> np.ndarray:
    """|dz/du| + |dz/dv|: per axis the smaller neighbour difference where the
    depth runs monotone through the pixel, 0 at a local extremum (thin
    occluder); a missing neighbour leaves the other one."""
    total = np.zeros_like(depth)
    for axis in (0, 1):
        padded = np.pad(np.where(depth > 0, depth, np.nan), [(1, 1) if a == axis else (0, 0)
                                                               for a in (0, 1)],
                        constant_values=np.nan)
        ahead = np.take(padded, range(2, padded.shape[axis]), axis=axis) - depth
        behind = depth - np.take(padded, range(0, padded.shape[axis] - 2), axis=axis)
        smaller = np.fmin(np.abs(ahead), np.abs(behind))
        keep = (ahead * behind > 0) | np.isnan(ahead) | np.isnan(behind)
        total += np.nan_to_num(np.where(keep, smaller, 0.0), nan=0.0)
    return total


def visible_in_depth(points, outward, depth, world_T_cam, K, sensor_range, tolerance,
                     pixel_slack):
    """(N,) bool: the protocol's depth test on a depth map rendered here: in the
    image and range, facing the camera, z <= pixel depth + tolerance +
    pixel_slack x local slope; a pixel that missed defers to its hit
    neighbours (2 x 2 around the point)."""
    height, width = depth.shape
    u, v, z, ok = _in_image(points, world_T_cam, K, height, width, sensor_range, outward)
    index = np.flatnonzero(ok)
    col, row = np.floor(u[index]).astype(int), np.floor(v[index]).astype(int)
    surface = depth[row, col]
    missed = surface <= 0
    if np.any(missed):
        c0 = np.floor(u[index][missed] - 0.5).astype(int)
        r0 = np.floor(v[index][missed] - 0.5).astype(int)
        corners = [depth[np.clip(r0 + dr, 0, height - 1), np.clip(c0 + dc, 0, width - 1)]
                   for dr in (0, 1) for dc in (0, 1)]
        stacked = np.where(np.stack(corners) > 0, np.stack(corners), np.inf)
        surface = surface.copy()
        surface[missed] = stacked.min(axis=0)
    slack = tolerance + pixel_slack * slope_per_pixel(depth)[row, col]
    visible = np.zeros(len(points), dtype=bool)
    visible[index] = np.isfinite(surface) & (surface > 0) & (z[index] <= surface + slack)
    return visible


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
                       mesh_path: str | None = None, method: str = "depth") -> np.ndarray:
    """Coverage (P,) after each pose frame of a trajectory record.

    method (visibility variant): "depth" applies the protocol to depth maps
    ray-cast here (a sensor of the recorded resolution); "ray" asks whether
    the exact ray to each point is free, an ideal infinitely fine sensor,
    which reads lower on detailed meshes (sub-pixel occluders hide points
    that a pixel of the recorded size sees past).
    """
    protocol = record["coverage_protocol"]
    image = record["image"]
    K = np.asarray(image["K"], dtype=np.float64)
    height, width = int(image["height"]), int(image["width"])
    box = record["scene"]["box"]
    objects, everything, inside = scene_triangles(record, mesh_path)
    points, outward = even_points(objects, np.asarray(box["minimum"]),
                                  np.asarray(box["maximum"]),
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
        if protocol["variant"] == "visibility" and method == "depth":
            depth = ray_cast_depth(world_T_cam, K, height, width, intersector)
            seen = visible_in_depth(points[todo], outward[todo], depth, world_T_cam, K,
                                    protocol["sensor_range"], protocol["depth_tolerance"],
                                    protocol["pixel_slack"])
        elif protocol["variant"] == "visibility":
            seen = visible_by_ray(points[todo], world_T_cam, K, height, width,
                                  protocol["sensor_range"], protocol["depth_tolerance"],
                                  intersector, outward[todo])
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
    parser.add_argument("--method", choices=("depth", "ray"), default="depth",
                        help="visibility from depth maps rendered here (the protocol) or from "
                             "exact rays to the points (an ideal sensor; reads lower)")
    args = parser.parse_args(argv)
    try:
        record = read_trajectory(args.trajectory)
    except TrajectoryFileError as error:
        raise SystemExit(str(error)) from error
    recomputed = recompute_coverage(record, args.points, args.seed, args.mesh, args.method)
    recorded = np.asarray(record["coverage"], dtype=np.float64)
    difference = np.abs(recomputed - recorded)
    print(f"poses {len(recorded)}  recorded AUC {recorded.mean():.4f}  "
          f"recomputed AUC {recomputed.mean():.4f}  max |difference| {difference.max():.4f}")
    for step in np.unique(np.linspace(0, len(recorded) - 1, 6).astype(int)):
        print(f"  pose {step:3d}: recorded {recorded[step]:.4f}  recomputed {recomputed[step]:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
