"""The one interface every next-best-view policy implements.

The runner calls ``reset`` once per trajectory, then ``choose`` once per NBV
step with an Observation and the candidate pose indices (the valid
neighbours of the current pose), and flies to the candidate returned. The
learned MACARONS planner implements the same interface: it reads only
``frames[i].rgb`` and ``frames[i].world_T_cam``. Policies that do not declare
``uses_ground_truth`` receive frames whose depth is NaN and whose mask is
all False (read-only), and no scene handle: depth cannot leak into them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from scenes.types import Box, Frame


@dataclass(frozen=True)
class Observation:
    """What a policy sees before choosing the next pose.

    step: NBV steps already taken (0 before the first move).
    pose_index: current pose on the scene's pose grid.
    visited: pose indices of every pose frame so far, in order (current last).
    frames: frames captured since the last decision, oldest first: the start
      frame at step 0, then the frames flown through, the last being the pose
      frame of ``pose_index``. Each carries its world_T_cam (4, 4). Empty when
      the policy declared ``needs_frames = False``.
    candidate_world_T_cam: (C, 4, 4) poses of the candidates, in their order.
    K: (3, 3) intrinsics; height, width: image size of every frame.
    box: the region to reconstruct (an input of the method, as in the paper).
    scene: the Scene, only for policies with ``uses_ground_truth``; else None.
    ground_truth: the trajectory's CoverageTracker (read it, never ``add``),
      only for policies with ``uses_ground_truth``; else None.
    """

    step: int
    pose_index: int
    visited: tuple[int, ...]
    frames: tuple[Frame, ...]
    candidate_world_T_cam: np.ndarray
    K: np.ndarray
    height: int
    width: int
    box: Box
    scene: Any = None
    ground_truth: Any = None


class Policy(ABC):
    """A next-best-view policy.

    name: the key used in configs and reports.
    needs_frames: the runner renders the frames flown through for it (policies
      that ignore images skip that cost; coverage is unaffected).
    uses_ground_truth: it may read depth, masks, the scene and true coverage.
    """

    name: str = "policy"
    needs_frames: bool = True
    uses_ground_truth: bool = False

    @abstractmethod
    def reset(self, box: Box, seed: int) -> None:
        """Start a new trajectory in a scene with this box; seeds its randomness."""

    @abstractmethod
    def choose(self, observation: Observation, candidates: np.ndarray) -> int:
        """One of ``candidates`` ((C,) int64 pose indices, C >= 1)."""


def prefer_unvisited(candidates: np.ndarray, visited: tuple[int, ...]) -> np.ndarray:
    """The candidates not visited yet, or all of them when every one was."""
    fresh = candidates[~np.isin(candidates, np.asarray(visited, dtype=np.int64))]
    return fresh if len(fresh) else candidates


def best_with_ties(candidates: np.ndarray, scores: np.ndarray, visited: tuple[int, ...],
                   rng: np.random.Generator) -> int:
    """The rule every scoring planner decides by (baselines and the learned planner alike):
    only unvisited candidates compete while there is one (REFERENCE: unvisited neighbours
    preferred); the best score wins, ties go to a seeded draw, and when no competitor scores
    above zero the choice is a seeded draw among them, as a random walk would make.

    candidates (C,) and scores (C,) in the same order; scores of visited candidates are
    ignored while an unvisited one exists (a policy may pass only the unvisited ones'). Never
    returning to a visited pose while a fresh one is offered is what keeps a planner whose
    scores have all gone to zero from oscillating between two poses."""
    candidates = np.asarray(candidates, dtype=np.int64)
    scores = np.asarray(scores, dtype=np.float64)
    if candidates.shape != scores.shape:
        raise ValueError(f"{len(candidates)} candidates for {len(scores)} scores")
    fresh = ~np.isin(candidates, np.asarray(visited, dtype=np.int64))
    competing = fresh if fresh.any() else np.ones(len(candidates), dtype=bool)
    pool, pool_scores = candidates[competing], scores[competing]
    if pool_scores.max() > 0:
        pool = pool[pool_scores >= pool_scores.max()]
    return int(rng.choice(pool))
