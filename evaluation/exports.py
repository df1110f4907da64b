"""What a learned trajectory leaves to look at, beside its trajectory file (evaluation.export):

* `<stem>.ply`: the final S_t, every row in S_t's order, coloured by the pixel each point was
  back-projected from (evaluation/surface_map.py); binary PLY, float32 x y z and uchar red green
  blue (15 bytes a point);
* `<stem>.glb`: one glTF binary any glTF viewer opens: the scene mesh (`scene_mesh`: the non-ground
  parts, one colour per part, the mean of its texture; the ground plane, a square some 10 box
  widths across, is left out), the camera path through every frame in flight order (`camera_path`,
  a polyline), a small frustum at every pose frame (`frustums`, line segments) and the map
  (`map`, a coloured point cloud: every row of S_t up to GLB_POINTS, else a uniform stride over
  them, so that the GLB stays near a megabyte; the PLY holds them all). Geometry is in the
  scene's world coordinates; scenes whose up axis is not +y get a node rotation to glTF's +y up;
* `<stem>.png`: an oblique view of the path over the map (matplotlib), the map's points within
  the camera box, at most PNG_POINTS of them;
* `<stem>.gif`: the flight, each pose frame the planner perceived as its RGB, perceived depth and
  true depth side by side (evaluation/flight_video.py).

Files are written through a temporary file renamed over the name, so a crash never leaves half
of one.
"""

from __future__ import annotations

import io
import os
import time
from pathlib import Path

import numpy as np
import trimesh

from evaluation.flight_video import gif_bytes
from scenes.camera import horizontal_axes, up_vector

# A frustum's depth, a fraction of the box diagonal.
FRUSTUM_DEPTH = 0.03
# Most map points in the GLB (a uniform stride over S_t's rows): 16 bytes a point.
GLB_POINTS = 60000
# Most map points drawn in the PNG (a uniform stride over S_t's rows).
PNG_POINTS = 30000


def _write(path: Path, data: bytes) -> int:
    temporary = path.with_name(f".{path.name}.tmp")
    with open(temporary, "wb") as handle:
        handle.write(data)
    os.replace(temporary, path)
    return len(data)


def ply_bytes(points: np.ndarray, colours: np.ndarray) -> bytes:
    """Binary little-endian PLY of points (N, 3) with uint8 colours (N, 3)."""
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    colours = np.asarray(colours, dtype=np.uint8).reshape(-1, 3)
    if len(points) != len(colours):
        raise ValueError(f"{len(points)} points but {len(colours)} colours")
    rows = np.zeros(len(points), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                        ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    rows["x"], rows["y"], rows["z"] = points.T
    rows["red"], rows["green"], rows["blue"] = colours.T
    header = ("ply\nformat binary_little_endian 1.0\ncomment MACARONS map S_t, world coordinates\n"
              f"element vertex {len(points)}\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    return header.encode("ascii") + rows.tobytes()


def _part_colour(part) -> np.ndarray:
    """(V, 4) uint8 vertex colours of a mesh part: its vertex colours, else the mean of its
    texture or face colours."""
    if part.vertex_colors is not None:
        rgb = part.vertex_colors
    else:
        source = part.texture if part.texture is not None else part.face_colors
        rgb = np.broadcast_to(np.asarray(source, dtype=np.float64).reshape(-1, 3).mean(axis=0).astype(np.uint8),
                              (len(part.vertices), 3))
    return np.concatenate([rgb, np.full((len(rgb), 1), 255, dtype=np.uint8)], axis=1)


def scene_trimesh(scene) -> trimesh.Trimesh:
    """The scene's non-ground parts as one vertex-coloured mesh."""
    parts = [part for part in scene.mesh.parts if not part.is_ground]
    meshes = [trimesh.Trimesh(vertices=part.vertices, faces=part.faces, vertex_colors=_part_colour(part),
                              process=False) for part in parts]
    return trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]


def polyline(vertices: np.ndarray) -> trimesh.path.Path3D:
    """One polyline through vertices (N, 3) in their order (no merging of repeated positions)."""
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    return trimesh.path.Path3D(entities=[trimesh.path.entities.Line(np.arange(len(vertices)))],
                               vertices=vertices, process=False)


def frustum_segments(world_T_cam: np.ndarray, K: np.ndarray, height: int, width: int,
                     depth: float) -> np.ndarray:
    """(P * 8, 2, 3) segments of a frustum `depth` deep at each camera (P, 4, 4): apex to the
    four image corners, and the corners' rectangle."""
    corners_px = np.array([[0, 0, 1], [width, 0, 1], [width, height, 1], [0, height, 1]], dtype=np.float64)
    corners_cam = corners_px @ np.linalg.inv(K).T * depth
    segments = []
    for pose in np.asarray(world_T_cam, dtype=np.float64).reshape(-1, 4, 4):
        apex = pose[:3, 3]
        corners = corners_cam @ pose[:3, :3].T + apex
        for i in range(4):
            segments.append((apex, corners[i]))
            segments.append((corners[i], corners[(i + 1) % 4]))
    return np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3)


def glb_stride(count: int) -> int:
    """Every how many rows of S_t the GLB's map keeps: at most GLB_POINTS of `count`."""
    return max(1, int(np.ceil(count / GLB_POINTS)))


def glb_bytes(scene, trajectory, points: np.ndarray, colours: np.ndarray) -> bytes:
    """The GLB of one trajectory (module docstring): scene_mesh, camera_path, frustums, map."""
    rotation = np.eye(4)
    if scene.up_axis != "y":
        e1, e2 = horizontal_axes(scene.up_axis)
        rotation[:3, :3] = np.stack([e1, up_vector(scene.up_axis), -e2])
    poses = np.asarray(trajectory.frame_world_T_cam, dtype=np.float64)
    pose_frames = poses[np.asarray(trajectory.frame_is_pose, dtype=bool)]
    segments = frustum_segments(pose_frames, scene.K, scene.height, scene.width,
                                FRUSTUM_DEPTH * scene.box.diagonal)
    frustums = trimesh.path.Path3D(
        entities=[trimesh.path.entities.Line([2 * i, 2 * i + 1]) for i in range(len(segments))],
        vertices=segments.reshape(-1, 3), process=False)
    stride = glb_stride(len(points))
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)[::stride]
    rgba = np.concatenate([np.asarray(colours, dtype=np.uint8).reshape(-1, 3)[::stride],
                           np.full((len(points), 1), 255, dtype=np.uint8)], axis=1)
    glb = trimesh.Scene()
    glb.add_geometry(scene_trimesh(scene), geom_name="scene_mesh", node_name="scene_mesh", transform=rotation)
    glb.add_geometry(polyline(poses[:, :3, 3]), geom_name="camera_path", node_name="camera_path",
                     transform=rotation)
    glb.add_geometry(frustums, geom_name="frustums", node_name="frustums", transform=rotation)
    if len(points):
        glb.add_geometry(trimesh.PointCloud(points, colors=rgba), geom_name="map",
                         node_name="map", transform=rotation)
    return glb.export(file_type="glb")


def png_bytes(scene, trajectory, points: np.ndarray, colours: np.ndarray) -> bytes:
    """The oblique view: the map's points within the camera box (at most PNG_POINTS, a uniform
    stride over the rows), the camera path over them, start and end marked; up is up."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e1, e2 = horizontal_axes(scene.up_axis)
    basis = np.stack([e1, e2, up_vector(scene.up_axis)])
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    inside = scene.camera_box.contains(points)
    shown, shown_colours = points[inside], np.asarray(colours).reshape(-1, 3)[inside]
    stride = max(1, int(np.ceil(len(shown) / PNG_POINTS)))
    shown, shown_colours = shown[::stride] @ basis.T, shown_colours[::stride]
    path = np.asarray(trajectory.frame_world_T_cam, dtype=np.float64)[:, :3, 3] @ basis.T
    # Framed on the scene box and the path (the camera box's empty margins left out).
    framed = np.concatenate([np.stack([scene.box.minimum, scene.box.maximum]) @ basis.T, path])
    low, high = framed.min(axis=0), framed.max(axis=0)
    figure = plt.figure(figsize=(6.4, 5.6), dpi=100)
    axes = figure.add_subplot(projection="3d")
    if len(shown):
        size = float(np.clip(20000 / len(shown), 0.5, 4.0))       # sparse maps in bigger dots
        axes.scatter(shown[:, 0], shown[:, 1], shown[:, 2], c=shown_colours / 255.0, s=size, linewidths=0,
                     depthshade=False)
    axes.plot(path[:, 0], path[:, 1], path[:, 2], color="crimson", linewidth=1.2)
    pose_path = path[np.asarray(trajectory.frame_is_pose, dtype=bool)]
    axes.scatter(pose_path[:, 0], pose_path[:, 1], pose_path[:, 2], color="crimson", s=4)
    axes.scatter(*path[0], color="limegreen", s=40, label="start", edgecolors="black")
    axes.scatter(*path[-1], color="gold", s=40, label="end", edgecolors="black")
    axes.set_xlim(low[0], high[0])
    axes.set_ylim(low[1], high[1])
    axes.set_zlim(low[2], high[2])
    axes.set_box_aspect(high - low)
    axes.view_init(elev=30, azim=-60)
    axes.set_axis_off()
    axes.legend(loc="upper left", fontsize=8)
    axes.set_title(f"{trajectory.scene_name} / {trajectory.policy} / start {trajectory.start_number}: "
                   f"{len(trajectory.pose_indices) - 1} steps, S_t {len(points):,} points", fontsize=9)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", bbox_inches="tight")
    plt.close(figure)
    return buffer.getvalue()


def write_exports(folder: Path, stem: str, scene, trajectory) -> dict:
    """<stem>.ply, .glb, .png and .gif of a trajectory that kept its map (run_trajectory's keep_map)
    in `folder` (no GIF without flight frames); returns {"ply", "glb", "png", "gif": file names,
    "points": rows of S_t, "bytes": {kind: size}, "glb_points": the map's points in the GLB,
    "seconds": the time writing them took}."""
    began = time.perf_counter()
    surface = trajectory.surface_map
    if surface is None:
        raise ValueError(f"{stem}: the trajectory kept no map to export (run_trajectory keep_map=True)")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    points, colours = surface.world_points(), surface.colours
    names = {kind: f"{stem}.{kind}" for kind in ("ply", "glb", "png")}
    sizes = {"ply": _write(folder / names["ply"], ply_bytes(points, colours)),
             "glb": _write(folder / names["glb"], glb_bytes(scene, trajectory, points, colours)),
             "png": _write(folder / names["png"], png_bytes(scene, trajectory, points, colours))}
    if trajectory.flight_frames is not None and len(trajectory.flight_frames):
        names["gif"] = f"{stem}.gif"
        sizes["gif"] = _write(folder / names["gif"], gif_bytes(trajectory.flight_frames))
    return {**names, "points": int(len(points)), "glb_points": len(points[::glb_stride(len(points))]),
            "bytes": sizes, "seconds": time.perf_counter() - began}
