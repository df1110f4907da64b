"""The trajectories of an evaluation as independent items, and the worker that flies them.

An evaluation is scene x start x policy. Each item is flown by an EvaluationWorker: in the
driver's process (`workers=1`) or in one of N Ray actors (evaluation/actor.py, spread by
macarons_launch/evaluate.py). A worker builds each scene and its ground-truth points once, the first time
an item needs it, writes the item's trajectory file and returns the trajectory; the driver puts
them back in the serial order, so results are the same for any number of workers (timings
apart). Trajectories run with one torch thread whatever the number of workers: parallelism is
across trajectories, and the same thread count keeps the learned planner's arithmetic, hence its
choices, the same.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, is_dataclass, replace
from pathlib import Path

import torch

from evaluation.config import LEARNED_POLICIES, EvaluationConfig
from evaluation.runner import Trajectory, ground_truth_points, run_trajectory, start_poses, trajectory_seed

TORCH_THREADS = 1


def scene_record(scene) -> dict:
    """What a trajectory file needs to rebuild the scene: its description plus
    the scene and camera settings it was built from (when the Scene has them)."""
    record = dict(scene.description())
    for attribute in ("config", "camera"):
        value = getattr(scene, attribute, None)
        if is_dataclass(value):
            record[f"{attribute}_settings"] = asdict(value)
    return record


@dataclass(frozen=True)
class EvaluationItem:
    """One trajectory to fly: `order` is its place in the serial order (scenes, then starts,
    then policies, as evaluation.runner.evaluate flies them)."""

    order: int
    scene_number: int
    start_number: int
    policy: str


def evaluation_items(n_scenes: int, config: EvaluationConfig) -> list[EvaluationItem]:
    """Every item of an evaluation of n_scenes scenes, in the serial order."""
    items = []
    for scene_number in range(n_scenes):
        for start_number in range(config.n_starts):
            for policy in config.policies:
                items.append(EvaluationItem(len(items), scene_number, start_number, policy))
    return items


@dataclass(frozen=True)
class ItemResult:
    """What a worker returns for an item: the trajectory and the record of its scene
    (scene_record, for results.json)."""

    item: EvaluationItem
    trajectory: Trajectory
    scene_record: dict


class EvaluationWorker:
    """Flies evaluation items. scenes_config: scenes.config.ScenesConfig (the scenes in order);
    trajectories_folder: where each trajectory's file is written (None: not written)."""

    def __init__(self, scenes_config, config: EvaluationConfig, trajectories_folder: str | Path | None):
        self.scenes_config = scenes_config
        self.config = config
        self.folder = None if trajectories_folder is None else Path(trajectories_folder)
        self._scenes: dict[int, tuple] = {}
        torch.set_num_threads(TORCH_THREADS)

    def scene(self, number: int):
        """(scene, ground-truth points, record) of scene `number`, built on first use."""
        if number not in self._scenes:
            from scenes.scene import build_scene, scene_mesh_for

            entry = self.scenes_config.scenes[number]
            scene = build_scene(scene_mesh_for(entry), entry, self.scenes_config.camera, entry.name)
            start_poses(scene, self.config.n_starts)            # too few starts: refused at once
            self._scenes[number] = (scene, ground_truth_points(scene, self.config, number), scene_record(scene))
        return self._scenes[number]

    def run(self, item: EvaluationItem, on_step=None) -> ItemResult:
        """Fly the item, write its exports (a learned policy's, with evaluation.export) and its
        trajectory file; the map the exports read stays here (the result carries no S_t)."""
        from evaluation.baselines import make_policy
        from evaluation.reports import trajectory_filename, write_trajectory

        scene, points, record = self.scene(item.scene_number)
        start = int(start_poses(scene, self.config.n_starts)[item.start_number])
        seed = trajectory_seed(self.config.seed, item.scene_number, item.start_number)
        writes = self.folder is not None and self.config.write_trajectories
        export = writes and self.config.export and item.policy in LEARNED_POLICIES
        trajectory = run_trajectory(scene, make_policy(item.policy, self.config), points, start, self.config,
                                    seed, item.start_number, on_step=on_step, keep_map=export)
        if export:
            from evaluation.exports import write_exports

            stem = trajectory_filename(trajectory).removesuffix(".json")
            trajectory = replace(trajectory, exports=write_exports(self.folder, stem, scene, trajectory))
        trajectory = replace(trajectory, surface_map=None, flight_frames=None)
        if writes:
            write_trajectory(self.folder, trajectory, scene, self.config, len(points), scene_entry=record)
        return ItemResult(item, trajectory, record)
