"""A Scene: geometry, its settings (boxes, pose grid, start poses) and a renderer."""

from __future__ import annotations

import numpy as np

from macarons_config.paths import portable_path
from scenes.camera import intrinsics
from scenes.config import CameraConfig, SceneConfig, ScenesConfig
from scenes.ground import with_ground
from scenes.loading import auto_up_axis, load_mesh
from scenes.mesh import SceneMesh
from scenes.pose_grid import PoseGrid, interpolate_poses
from scenes.procedural import generate
from scenes.raycast import SceneGeometry
from scenes.render import Renderer, Shading
from scenes.settings import build_pose_grid, camera_box, choose_start_poses, scene_box, training_start_pose
from scenes.types import Box, Frame

CONVENTION = ("world_T_cam 4x4 maps camera to world coordinates; OpenCV camera axes "
              "(x right, y down, z forward); pixel centres at +0.5; square pixels; "
              "field of view on the short image side; depth is z-depth along the optical axis; "
              "world coordinates are the mesh file's own (file_T_world applied by the loader)")


class Scene:
    """A scene ready to fly through.

    name; mesh (SceneMesh, ground part included when added); box (region to
    reconstruct); camera_box (where camera positions live); pose_grid;
    start_poses (S,) int64; height, width, fov_deg and K (3, 3) of every render;
    up_axis ("x", "y" or "z"), which the pose grid's elevations are measured from.
    """

    def __init__(self, name: str, mesh: SceneMesh, box: Box, camera_box: Box, pose_grid: PoseGrid,
                 start_poses: np.ndarray, camera: CameraConfig, geometry: SceneGeometry,
                 renderer: Renderer, config: SceneConfig):
        self.name = name
        self.mesh = mesh
        self.box = box
        self.camera_box = camera_box
        self.pose_grid = pose_grid
        self.start_poses = np.asarray(start_poses, dtype=np.int64)
        self.height, self.width, self.fov_deg = camera.height, camera.width, camera.fov_deg
        self.K = intrinsics(self.height, self.width, self.fov_deg)
        self.camera = camera
        self.config = config
        self.geometry = geometry
        self.renderer = renderer

    @property
    def up_axis(self) -> str:
        """Like the box, an input of the user (or the file's convention), not ground truth."""
        return self.mesh.up_axis

    def render(self, world_T_cam: np.ndarray) -> Frame:
        """RGB, z-depth and hit mask seen from a pose, at the scene's image size."""
        return self.renderer.render(world_T_cam, self.K, self.height, self.width)

    def render_pose(self, pose_index: int) -> Frame:
        return self.render(self.pose_grid.world_T_cam(int(pose_index)))

    def neighbours(self, pose_index: int) -> np.ndarray:
        """(k,) int64 sorted valid neighbours (REFERENCE.md 'candidate poses')."""
        return self.pose_grid.neighbours(int(pose_index))

    def fly(self, from_index: int, to_index: int, n_frames: int) -> np.ndarray:
        """(n_frames, 4, 4) world_T_cam on the way; the last one is the target pose."""
        return interpolate_poses(self.pose_grid, from_index, to_index, n_frames)

    def surface_triangles(self, include_ground: bool = False) -> np.ndarray:
        """(F, 3, 3) float64 world triangles of the geometry (ground only when asked)."""
        keep = np.ones(len(self.geometry.triangles), bool) if include_ground else ~self.geometry.face_is_ground
        return self.geometry.triangles[keep]

    def inside(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: inside the non-ground geometry. Watertight parts are exact
        (winding number; overlapping parts give their union); open parts, as in
        most asset files, use a back-face vote of eight rays (SceneGeometry.inside)."""
        return self.geometry.inside(points)

    def training_start(self, seed: int) -> int:
        """The start pose of a training trajectory seeded by `seed`: drawn among the valid poses
        with a valid neighbour, never one of the evaluation's start poses (self.start_poses)."""
        return training_start_pose(self.pose_grid, self.start_poses, np.random.default_rng(seed))

    def description(self) -> dict:
        """JSON-ready settings of the scene (recorded in every output)."""
        grid = self.pose_grid
        return {
            "name": self.name,
            "source": portable_path(self.mesh.source),
            "up_axis": self.mesh.up_axis,
            "file_T_world": self.mesh.file_T_world.tolist(),
            "box": {"minimum": self.box.minimum.tolist(), "maximum": self.box.maximum.tolist()},
            "camera_box": {"minimum": self.camera_box.minimum.tolist(),
                           "maximum": self.camera_box.maximum.tolist()},
            "ground": bool(any(part.is_ground for part in self.mesh.parts)),
            "pose_grid": {
                "shape": list(grid.shape),
                "axis_positions": [axis.tolist() for axis in grid.axis_positions],
                "elevations_deg": grid.elevations_deg.tolist(),
                "azimuths_deg": grid.azimuths_deg.tolist(),
                "n_poses": grid.n_poses,
                "n_valid": int(grid.valid.sum()),
                "index_order": "C order over (x, y, z, elevation, azimuth)",
            },
            "start_poses": self.start_poses.tolist(),
            "image": {"height": self.height, "width": self.width, "fov_deg": self.fov_deg,
                      "K": self.K.tolist()},
            "n_faces": self.mesh.n_faces,
            "convention": CONVENTION,
        }


def build_scene(mesh: SceneMesh, config: SceneConfig, camera: CameraConfig, name: str | None = None,
                shading: Shading = Shading()) -> Scene:
    """Compute every setting of a scene from its mesh and config.

    config.up_axis 'auto' keeps mesh.up_axis. Raises ConfigError (bad box,
    grid too small) or ValueError naming the scene when no usable poses exist.
    """
    name = name or config.name
    if config.up_axis != "auto" and config.up_axis != mesh.up_axis:
        mesh = SceneMesh(mesh.parts, mesh.source, config.up_axis, mesh.file_T_world)
    mesh = mesh.with_parts([p for p in mesh.parts if not p.is_ground])
    box = scene_box(mesh, config)
    cam_box = camera_box(box, mesh.up_axis, config)
    if config.ground:
        horizontal = [a for a in range(3) if a != "xyz".index(mesh.up_axis)]
        half = config.ground_extent * 0.5 * float(max(cam_box.extent[horizontal]))
        mesh = with_ground(mesh, box, half, seed=config.seed)
    geometry = SceneGeometry(mesh)
    renderer = Renderer(geometry, mesh.up_axis, shading, supersample=camera.supersample)
    grid = build_pose_grid(geometry, box, cam_box, mesh.up_axis, config, camera)
    if not grid.valid.any():
        raise ValueError(f"scene {name!r} ({mesh.source}): every grid pose is inside or too close to geometry; "
                         f"lower scene.settings.clearance or enlarge the camera box")
    starts = choose_start_poses(renderer, grid, camera, config.n_start_poses, config.start_min_fraction,
                                config.start_seed, name)
    return Scene(name, mesh, box, cam_box, grid, starts, camera, geometry, renderer, config)


def scene_mesh_for(config: SceneConfig) -> SceneMesh:
    """The SceneMesh a config names: a procedural family + seed or a file."""
    if config.source == "procedural":
        return generate(config.family, config.seed)
    up_axis = auto_up_axis(config.path) if config.up_axis == "auto" else config.up_axis
    return load_mesh(config.path, up_axis)


def load_scenes(config: ScenesConfig) -> list[Scene]:
    """Every scene of a ScenesConfig, built in order."""
    return [build_scene(scene_mesh_for(s), s, config.camera, s.name) for s in config.scenes]
