"""Thin Ray actor around LearnerService: weights go into the object store once per version and
every explorer gets the same ObjectRef. Created with num_cpus=0 (REFERENCE: on a 2-core box,
actors asking for a CPU each stay pending) and max_restarts, so a dead learner comes back from
its last checkpoint (its constructor restores it); calls are not retried (not all idempotent).
"""

from __future__ import annotations

import ray

from learner.service import LearnerService, LearnerSpec


class LearnerActor:
    def __init__(self, spec: LearnerSpec):
        self.service = LearnerService(spec)
        self._published: tuple[int, list] | None = None

    def pid(self) -> int:
        import os

        return os.getpid()

    def start(self) -> bool:
        return self.service.start()

    @ray.method(enable_task_events=False)     # asked by every explorer every step
    def status(self) -> dict:
        return self.service.status()

    @ray.method(enable_task_events=False)
    def weights_ref(self) -> tuple[int, list]:
        """(version, [ObjectRef of the state dicts]); the ref is put once per version (inside a
        list so Ray hands over the reference, not the weights). The state dicts are CPU tensors
        (Learner.weights), so any node can read them; each explorer loads them onto its device."""
        version = self.service.learner.version
        if self._published is None or self._published[0] != version:
            version, weights = self.service.weights()
            self._published = (version, [ray.put(weights)])
        return self._published

    def stop(self) -> dict:
        return self.service.stop()


def remote_learner(spec: LearnerSpec, name: str | None = None, placement: dict | None = None):
    """A restartable learner actor handle; `name`: the name explorers find it by (ray.get_actor);
    placement: {"num_gpus", "resources"} it asks Ray for (macarons_launch.devices.placement)."""
    placement = placement or {}
    return ray.remote(LearnerActor).options(num_cpus=0, num_gpus=placement.get("num_gpus", 0),
                                            resources=placement.get("resources") or None, max_restarts=-1,
                                            max_task_retries=0, max_concurrency=4, name=name).remote(spec)
