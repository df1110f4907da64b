"""Scene settings computed from the geometry alone, free of units: the scene
box, the camera box, the pose grid with its invalid poses, and start poses.
Every length is a fraction of the scene box."""

from __future__ import annotations

import numpy as np

from macarons_config.errors import ConfigError
from scenes.camera import AXES, intrinsics
from scenes.config import CameraConfig, SceneConfig
from scenes.mesh import SceneMesh
from scenes.pose_grid import PoseGrid
from scenes.raycast import SceneGeometry
from scenes.render import Renderer
from scenes.types import Box

# Start-pose screening renders this many rows (columns follow the aspect):
# enough to tell "sees the monument" from "sees sky and ground".
_SCREEN_ROWS = 18
_SCREEN_BATCH = 256


def scene_box(mesh: SceneMesh, config: SceneConfig) -> Box:
    """The region to reconstruct: config.box, else bounds of the non-ground geometry.

    A flat axis (a single plane) is padded by 1% of the largest extent so the
    box has volume. Raises ConfigError for an explicit box with no geometry.
    """
    if config.box is not None:
        box = Box(np.array(config.box[:3]), np.array(config.box[3:]))
        if not _box_has_geometry(mesh, box):
            raise ConfigError("scene.box", f"scene {config.name!r}: the box {list(config.box)} "
                                           f"contains none of the geometry of {mesh.source}")
        return box
    minimum, maximum = mesh.bounds()
    extent = maximum - minimum
    pad = np.where(extent <= 1e-9 * max(float(extent.max()), 1e-300), 0.005 * extent.max(), 0.0)
    if extent.max() <= 0:
        raise ConfigError("scene.box", f"scene {config.name!r}: the geometry of {mesh.source} is a single point")
    return Box(minimum - pad, maximum + pad)


def _box_has_geometry(mesh: SceneMesh, box: Box) -> bool:
    for part in mesh.object_parts:
        triangles = part.triangles
        # A face overlaps the box when some point of it lies inside: test its
        # corners, centroid and edge midpoints.
        samples = np.concatenate([triangles, triangles.mean(axis=1, keepdims=True),
                                  0.5 * (triangles + np.roll(triangles, 1, axis=1))], axis=1)
        if np.any(box.contains(samples.reshape(-1, 3))):
            return True
    return False


def camera_box(box: Box, up_axis: str, config: SceneConfig) -> Box:
    """Where camera positions live: the box widened horizontally by
    camera_box_margin of its largest horizontal extent, raised by
    camera_box_top of its height; its floor camera_box_bottom of the height
    above the box bottom with a ground (below the box, mirrored, without one).
    The height used is at least a quarter of the largest horizontal extent."""
    up = AXES[up_axis]
    horizontal = [a for a in range(3) if a != up]
    # A flat scene (terrain, a single plane) still gets room above it: heights
    # count at least a quarter of the largest horizontal extent.
    height = max(box.extent[up], 0.25 * max(box.extent[horizontal]))
    margin = config.camera_box_margin * max(box.extent[horizontal])
    minimum, maximum = box.minimum.copy(), box.maximum.copy()
    minimum[horizontal] -= margin
    maximum[horizontal] += margin
    maximum[up] += config.camera_box_top * height
    if config.ground:
        minimum[up] += config.camera_box_bottom * height
    else:
        minimum[up] -= config.camera_box_top * height
    return Box(minimum, maximum)


def grid_counts(extent: np.ndarray, n_positions: float) -> tuple[int, int, int]:
    """Positions per world axis, proportional to the camera box's extent, at
    least 2 each, with a product close to n_positions."""
    extent = np.asarray(extent, dtype=np.float64)
    spacing = (np.prod(extent) / max(n_positions, 1.0)) ** (1.0 / 3.0)
    counts = np.maximum(2, np.rint(extent / spacing)).astype(int)
    return tuple(int(c) for c in counts)


def build_pose_grid(geometry: SceneGeometry, box: Box, cam_box: Box, up_axis: str,
                    config: SceneConfig, camera: CameraConfig) -> PoseGrid:
    """The 5D grid on cam_box with poses inside or within config.clearance box
    diagonals of geometry (ground excluded) marked invalid."""
    grid_poses = config.grid_poses if config.grid_poses is not None else camera.grid_poses
    n_orientations = len(config.elevations_deg) * config.n_azimuths
    counts = grid_counts(cam_box.extent, grid_poses / n_orientations)
    axes = [np.linspace(cam_box.minimum[a], cam_box.maximum[a], counts[a]) for a in range(3)]
    azimuths = np.arange(config.n_azimuths) * (360.0 / config.n_azimuths)
    grid = PoseGrid(axes, config.elevations_deg, azimuths, up_axis)
    positions = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    blocked = geometry.inside(positions)
    if config.clearance > 0:
        free = np.flatnonzero(~blocked)
        distance = geometry.distance_to_surface(positions[free])
        blocked[free[distance < config.clearance * box.diagonal]] = True
    valid = np.repeat(~blocked, n_orientations)
    return grid.with_valid(valid)


def screening_size(camera: CameraConfig) -> tuple[int, int]:
    """(rows, cols) of the cheap renders that screen start poses, same aspect and fov."""
    rows = min(_SCREEN_ROWS, camera.height)
    cols = max(1, int(round(rows * camera.width / camera.height)))
    return rows, cols


def choose_start_poses(renderer: Renderer, grid: PoseGrid, camera: CameraConfig,
                       count: int, min_fraction: float, seed: int, scene_name: str) -> np.ndarray:
    """(count,) int64 distinct valid poses, each with a valid neighbour, that see the scene.

    Poses are screened in a seeded order by the share of their low-res pixels
    on non-ground geometry; the first `count` with at least min_fraction are
    taken. When fewer qualify (a small object in a wide box), the rest are the
    best-seeing remaining poses. Raises ValueError naming the scene when fewer
    than `count` poses see any geometry at all.
    """
    rows, cols = screening_size(camera)
    K = intrinsics(rows, cols, camera.fov_deg)
    order = np.random.default_rng(seed).permutation(np.flatnonzero(grid.valid))
    chosen: list[int] = []
    seen = np.zeros(len(order))
    for begin in range(0, len(order), _SCREEN_BATCH):
        batch = order[begin:begin + _SCREEN_BATCH]
        seen[begin:begin + len(batch)] = renderer.hit_fractions(grid.world_T_cam(batch), K, rows, cols)
        for offset in np.flatnonzero(seen[begin:begin + len(batch)] >= min_fraction):
            if len(grid.neighbours(int(batch[offset]))):
                chosen.append(int(batch[offset]))
                if len(chosen) == count:
                    return np.array(chosen, dtype=np.int64)
    # A stable sort keeps the seeded order among equally good poses.
    for position in np.argsort(-seen, kind="stable"):
        if seen[position] <= 0 or len(chosen) == count:
            break
        pose = int(order[position])
        if pose not in chosen and len(grid.neighbours(pose)):
            chosen.append(pose)
    if len(chosen) < count:
        raise ValueError(f"scene {scene_name!r}: only {len(chosen)} of {len(order)} valid poses with neighbours "
                         f"see any geometry; need {count} start poses. Lower scene.settings.n_start_poses "
                         f"or check the camera box and clearance.")
    return np.array(chosen, dtype=np.int64)


def training_start_pose(grid: PoseGrid, evaluation_starts: np.ndarray, rng: np.random.Generator) -> int:
    """A training trajectory's start: a valid pose with a valid neighbour, drawn uniformly with
    `rng`, that is none of the scene's evaluation start poses (all n_start_poses of them, so that
    no evaluation, whatever its n_starts, judges a planner from a pose it trained from; the
    paper's "different, random starting camera poses"). Raises ValueError when no such pose
    exists."""
    excluded = np.asarray(evaluation_starts, dtype=np.int64)
    candidates = np.setdiff1d(np.flatnonzero(grid.valid), excluded)
    # A seeded permutation visited in order: the first pose with a neighbour is a uniform draw
    # among those that have one, without listing every pose's neighbours first.
    for pose in rng.permutation(candidates):
        if len(grid.neighbours(int(pose))):
            return int(pose)
    raise ValueError(f"no valid pose with a valid neighbour outside the {len(excluded)} evaluation start poses")
