"""The ground truth an explorer logs about its trajectories and never trains on.

The explorers do not read ground truth themselves: the launch layer builds a GroundTruthLog
(macarons_launch/plan.py: evaluation.explorer_log.ExplorerGroundTruth, the evaluation's coverage protocol
and learning diagnostics) and hands it to workers.service.ExplorerService in its spec (None:
nothing logged). It travels in the spec to the explorer actors, so it must pickle.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any


class GroundTruthLog(ABC):
    """Asked before each trajectory for its learning diagnostics, and after it for what its
    summary gains."""

    @abstractmethod
    def diagnostics(self, scene: Any, scene_index: int) -> Any:
        """The learning diagnostics of the next trajectory on `scene` (index `scene_index` in the
        run's scene list): an observer the explorer shows its frames and decisions to
        (workers.explorer.Explorer.run(diagnostics=...)), or None when they are off."""

    @abstractmethod
    def summary(self, scene: Any, scene_index: int, pose_indices: Any, diagnostics: dict | None) -> dict:
        """The entries the finished trajectory's summary gains: its ground-truth coverage after
        each pose frame (pose_indices, in order) when that is logged, and the diagnostics'
        summary (`diagnostics`: the observer's summary(), None without one)."""
