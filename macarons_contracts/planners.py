"""How the evaluation is handed the learned planners it flies, without importing the room that
builds them (workers/planner.py).

The launch layer gives evaluation.config.EvaluationConfig.from_cfg a reader of the planners'
settings (workers.planner.PlannerSettings.from_cfg: (cfg, weights, seed) -> LearnedPlanners);
what it reads travels as EvaluationConfig.planner (pickled to the evaluation's Ray actors), and
evaluation.baselines.make_policy asks it for a planner by name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

from macarons_contracts.policy import Policy


class LearnedPlanners(ABC):
    """The learned planners' settings as the evaluation sees them.

    models: the models config their networks are built for (a weights file is checked against
    it before any scene is built); weights: the weights file of the trained variants (None
    until one is chosen); preset: the configured preset's name (named when a file does not fit).
    """

    models: Any
    weights: str | None
    preset: str | None

    @abstractmethod
    def with_weights(self, path: str) -> "LearnedPlanners":
        """The same settings with the trained variants' weights file `path`."""

    @abstractmethod
    def policy(self, name: str, max_frames: int) -> Policy:
        """A fresh planner for the learned policy `name`; max_frames bounds the frames of one
        trajectory. ValueError for a name it does not know."""

    @abstractmethod
    def as_dict(self) -> dict:
        """A JSON-ready copy, recorded in every output."""
