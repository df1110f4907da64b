"""The three baseline policies: random walk, volumetric information gain, greedy oracle."""

from __future__ import annotations

import numpy as np

from evaluation.config import LEARNED_POLICIES, EvaluationConfig
from evaluation.policy import best_with_ties, prefer_unvisited
from evaluation.voxels import OccupancyGrid
from macarons_contracts.policy import Observation, Policy
from scenes.types import Box


class RandomWalk(Policy):
    """A random valid neighbour, unvisited ones preferred (seeded per trajectory)."""

    name = "random"
    needs_frames = False
    uses_ground_truth = False

    def __init__(self):
        self.rng = np.random.default_rng(0)

    def reset(self, box: Box, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def choose(self, observation: Observation, candidates: np.ndarray) -> int:
        return int(self.rng.choice(prefer_unvisited(candidates, observation.visited)))


class VolumetricInformationGain(Policy):
    """Classic next-best-view with perfect depth: a voxel grid over the scene box
    (unknown / free / occupied) integrates the ground-truth depth of every
    captured frame; the candidate whose rays cross the most unknown voxels
    before the first occupied one wins.

    cells: voxels along the box's longest side; ray_stride: pixel stride of the
    rays; sensor_range: fraction of the box diagonal (the coverage setting).
    """

    name = "volumetric"
    needs_frames = True
    uses_ground_truth = True

    def __init__(self, cells: int, ray_stride: int, sensor_range: float):
        self.cells = cells
        self.ray_stride = ray_stride
        self.sensor_range_fraction = sensor_range
        self.grid: OccupancyGrid | None = None
        self.sensor_range = 0.0
        self.rng = np.random.default_rng(0)

    def reset(self, box: Box, seed: int) -> None:
        self.grid = OccupancyGrid(box, self.cells)
        self.sensor_range = self.sensor_range_fraction * box.diagonal
        self.rng = np.random.default_rng(seed)

    def choose(self, observation: Observation, candidates: np.ndarray) -> int:
        if self.grid is None:
            raise RuntimeError("reset() must be called before choose()")
        for frame in observation.frames:
            self.grid.integrate(frame.depth, frame.world_T_cam, observation.K,
                                self.sensor_range, self.ray_stride)
        # Only the candidates that compete are scored (best_with_ties: unvisited first).
        competing = np.isin(candidates, prefer_unvisited(candidates, observation.visited))
        scores = [self.grid.score(world_T_cam, observation.K, observation.height,
                                  observation.width, self.sensor_range, self.ray_stride)
                  for world_T_cam in observation.candidate_world_T_cam[competing]]
        return best_with_ties(candidates[competing], np.asarray(scores), observation.visited, self.rng)


class GreedyOracle(Policy):
    """The candidate whose pose frame newly covers the most ground-truth points.

    It renders every candidate's frame and asks the trajectory's coverage
    tracker for the true gain: the upper reference for one-step planners.
    """

    name = "oracle"
    needs_frames = False
    uses_ground_truth = True

    def __init__(self):
        self.rng = np.random.default_rng(0)

    def reset(self, box: Box, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def choose(self, observation: Observation, candidates: np.ndarray) -> int:
        if observation.scene is None or observation.ground_truth is None:
            raise RuntimeError("the greedy oracle needs the scene and the coverage tracker")
        competing = prefer_unvisited(candidates, observation.visited)
        gains = []
        for candidate in competing:
            frame = observation.scene.render_pose(int(candidate))
            gains.append(observation.ground_truth.gain(frame.depth, frame.world_T_cam))
        return best_with_ties(competing, np.asarray(gains), observation.visited, self.rng)


def make_policy(name: str, config: EvaluationConfig) -> Policy:
    """A fresh policy object for a configured name."""
    if name == "random":
        return RandomWalk()
    if name == "volumetric":
        return VolumetricInformationGain(config.volumetric.cells, config.volumetric.ray_stride,
                                         config.coverage.sensor_range)
    if name == "oracle":
        return GreedyOracle()
    if name in LEARNED_POLICIES:
        # The learned planners are built by their own room (workers/planner.py), whose settings
        # the launch layer handed in as config.planner (macarons_contracts.planners).
        if config.planner is None:
            raise ValueError(f"policy {name!r} needs the planner settings (EvaluationConfig.planner)")
        return config.planner.policy(name, max_frames=1 + config.steps * config.frames_per_step)
    raise ValueError(f"unknown policy {name!r}")
