"""The ground truth an explorer logs about its trajectories and never trains on.

The explorers do not read ground truth themselves: the launch layer builds a GroundTruthLog
(macarons_launch/plan.py: evaluation.explorer_log.ExplorerGroundTruth, the evaluation's coverage protocol
and learning diagnostics) and hands it to workers.service.ExplorerService in its spec (None:
nothing logged). It travels in the spec to the explorer actors, so it must pickle.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any


class TrajectoryObserver(ABC):
    """What an explorer shows one trajectory to (its learning diagnostics,
    evaluation.learning_diagnostics.TrajectoryDiagnostics): the rendered frames and what was
    perceived of them, each pose frame, each scoring of candidates. Nothing it computes flows back
    into the trajectory."""

    @abstractmethod
    def frames(self, frames: Any, perceived: Any) -> None:
        """Frames the explorer rendered (scenes.types.Frame) and what it perceived of them, in order."""

    @abstractmethod
    def add_pose_frame(self, frame: Any) -> None:
        """The trajectory reached a pose; `frame` is that pose's frame."""

    @abstractmethod
    def decision(self, step: int, decision: Any, candidates: Any) -> None:
        """One scoring of candidates (workers.reconstruction.Decision) of NBV step `step`;
        candidates: their pose indices, in the order of decision.gains."""

    @abstractmethod
    def values(self) -> dict:
        """The values measured so far (cheap: a live display asks for them)."""

    @abstractmethod
    def summary(self) -> dict:
        """What the trajectory's summary records of them."""


class GroundTruthLog(ABC):
    """Asked before each trajectory for its learning diagnostics, and after it for what its
    summary gains."""

    @abstractmethod
    def diagnostics(self, scene: Any, scene_index: int) -> TrajectoryObserver | None:
        """The learning diagnostics of the next trajectory on `scene` (index `scene_index` in the
        run's scene list): an observer the explorer shows its frames and decisions to
        (workers.explorer.Explorer.run(diagnostics=...)), or None when they are off."""

    @abstractmethod
    def summary(self, scene: Any, scene_index: int, pose_indices: Any, diagnostics: dict | None) -> dict:
        """The entries the finished trajectory's summary gains: its ground-truth coverage after
        each pose frame (pose_indices, in order) when that is logged, and the diagnostics'
        summary (`diagnostics`: the observer's summary(), None without one)."""
