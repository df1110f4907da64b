"""A tiny procedural scene and one ground-truth-depth trajectory, shared by the explorer tests."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from models.config import ModelsConfig
from scenes.config import ScenesConfig
from scenes.scene import load_scenes
from workers.config import ExplorerConfig
from workers.explorer import Explorer
from models.networks import Networks

ROOT = Path(__file__).resolve().parents[2]
TOLERANCE = 0.01


def tiny_preset() -> dict:
    return OmegaConf.to_container(OmegaConf.load(ROOT / "conf/preset/tiny.yaml"), resolve=True)


@functools.lru_cache(maxsize=None)
def castle():
    return load_scenes(ScenesConfig.from_dict({"procedural": [{"family": "castle", "seed": 0}]},
                                              tiny_preset()["camera"]))[0]


def models_config() -> ModelsConfig:
    return ModelsConfig.from_dict(tiny_preset()["models"])


def explorer_config(**changes) -> ExplorerConfig:
    values = dict(steps=12, frames_per_step=2, initial_frames=2, proxies=4000, occupancy_queries=512,
                  cells=50, cell_capacity=200, refill_points=200, refill_every=3, epsilon=0.04,
                  point_fraction=0.1, sensor_range=1.0, carving_tolerance=TOLERANCE,
                  history_tolerance=TOLERANCE, carving_threshold=0.95)
    values.update(changes)
    return ExplorerConfig.from_dict(values, {"schedule": "arctan", "start_fraction": 0.0,
                                             "end_fraction": 0.5, "sharpness": 10.0})


@functools.lru_cache(maxsize=None)
def ground_truth_run():
    scene = castle()
    models = models_config()
    explorer = Explorer(explorer_config(), models, Networks.fresh(models, 0), depth="ground_truth")
    return scene, explorer.run(scene, int(scene.start_poses[0]), seed=1)


def world_pose(normalised: np.ndarray, scale: float) -> np.ndarray:
    pose = np.array(normalised, dtype=np.float64)
    pose[:3, 3] *= scale
    return pose
