"""Thin Ray actor around EvaluationWorker (evaluation/worker.py): one per evaluation worker,
each building the scenes it is given items of, once. Created with num_cpus=0 like the training
actors (REFERENCE: on a small machine actors asking for a CPU each stay pending); the number of
workers is what bounds the load."""

from __future__ import annotations

import ray

from evaluation.worker import EvaluationItem, EvaluationWorker, ItemResult


class EvaluationActor:
    def __init__(self, scenes_config, config, trajectories_folder: str):
        self.worker = EvaluationWorker(scenes_config, config, trajectories_folder)

    def run(self, item: EvaluationItem) -> ItemResult:
        return self.worker.run(item)


def remote_evaluator(scenes_config, config, trajectories_folder: str, placement: dict | None = None):
    """An evaluation actor handle (not restarted: a failed trajectory fails the evaluation);
    placement: {"num_gpus", "resources"} it asks Ray for (None: neither)."""
    placement = placement or {}
    return ray.remote(EvaluationActor).options(num_cpus=0, num_gpus=placement.get("num_gpus", 0),
                                               resources=placement.get("resources") or None,
                                               max_restarts=0).remote(scenes_config, config, trajectories_folder)
