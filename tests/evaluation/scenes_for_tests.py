"""Small real Scenes for the evaluation tests, built by the scenes room from
mesh files written here (so the recompute script can reload them)."""

from __future__ import annotations

from pathlib import Path

import trimesh

from evaluation.config import EvaluationConfig
from scenes.config import ScenesConfig
from scenes.scene import load_scenes


def blocks_mesh() -> trimesh.Trimesh:
    """A tower beside a long low wall: enough self-occlusion for planning to matter."""
    tower = trimesh.creation.box(extents=(1.0, 1.0, 2.0)).apply_translation((0, 0, 1.0))
    wall = trimesh.creation.box(extents=(3.0, 0.3, 0.8)).apply_translation((0, 1.2, 0.4))
    return trimesh.util.concatenate([tower, wall])


def blocks_scene(folder: Path, height: int = 36, width: int = 64, grid_poses: int = 2000):
    path = Path(folder) / "blocks.ply"
    blocks_mesh().export(path)
    config = ScenesConfig.from_dict(
        {"files": [{"path": str(path), "up_axis": "z"}], "settings": {"grid_poses": grid_poses}},
        {"height": height, "width": width, "grid_poses": grid_poses})
    return load_scenes(config)[0]


def small_config(**changes) -> EvaluationConfig:
    section = dict(n_points=2000, steps=6, n_starts=2, frames_per_step=2, sensor_range=1.0,
                   depth_tolerance=0.005, cover_distance=0.03, voxel_cells=16, ray_stride=4,
                   progress=False)
    policy = changes.pop("policy", ["random", "volumetric", "oracle"])
    section.update(changes)
    return EvaluationConfig.from_dict(section, policy=policy, seed=0)
