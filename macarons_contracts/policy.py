"""The one interface every next-best-view policy implements, and what it observes.

The evaluation runner (evaluation/runner.py) calls ``reset`` once per trajectory, then
``choose`` once per NBV step with an Observation and the candidate pose indices (the valid
neighbours of the current pose), and flies to the candidate returned. The baselines
(evaluation/baselines.py) and the learned MACARONS planner (workers/planner.py) implement it
alike, which is why it lives here: the planner reads only ``frames[i].rgb`` and
``frames[i].world_T_cam``. Policies that do not declare ``uses_ground_truth`` receive frames
whose depth is NaN and whose mask is all False (read-only), and no scene handle: depth cannot
leak into them.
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
