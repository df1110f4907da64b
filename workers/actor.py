"""Thin Ray actor around ExplorerService. num_cpus=0 (REFERENCE: a 1-CPU request per actor
leaves the extras pending on a 2-core box), max_restarts: a dead explorer comes back, opens its
memory group again and continues with the next trajectory (the cut one stays readable up to
its last committed step). max_concurrency=2: progress() and stop() answer while run() flies.
"""

from __future__ import annotations

import ray

from workers.service import ExplorerService, ExplorerSpec


class _RayLink:
    """The learner as the explorer sees it: status every step, weights by one shared ObjectRef
    per version (fetched from the object store, never a copy per call)."""

    def __init__(self, learner):
        self.learner = learner
        self._cached: tuple[int, dict] | None = None

    def status(self) -> dict:
        return ray.get(self.learner.status.remote(), timeout=60)

    def weights(self) -> tuple[int, dict]:
        version, (ref,) = ray.get(self.learner.weights_ref.remote(), timeout=60)
        if self._cached is None or self._cached[0] != version:
            self._cached = (version, ray.get(ref, timeout=120))
        return self._cached


class ExplorerActor:
    def __init__(self, spec: ExplorerSpec, explorer_id: int, learner):
        self.service = ExplorerService(spec, explorer_id, _RayLink(learner))

    def run(self, trajectories: int | None) -> list[dict]:
        return self.service.run(trajectories)

    def progress(self) -> dict:
        return self.service.progress()

    def finished(self) -> list[dict]:
        return list(self.service.finished)

    def stop(self) -> bool:
        self.service.stop()
        return True

    def close(self) -> bool:
        self.service.close()
        return True


def remote_explorer(spec: ExplorerSpec, explorer_id: int, learner):
    """A restartable explorer actor handle."""
    return ray.remote(ExplorerActor).options(num_cpus=0, max_restarts=-1, max_task_retries=0,
                                             max_concurrency=2).remote(spec, explorer_id, learner)
