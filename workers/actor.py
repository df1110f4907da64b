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
    def __init__(self, spec: ExplorerSpec, explorer_id: int, learner_name: str):
        # The learner by name, not a handle passed in: a handle is a reference argument, which
        # Ray cannot keep for the restarts it is asked for (ray-project/ray#53727).
        self.service = ExplorerService(spec, explorer_id, _RayLink(ray.get_actor(learner_name)))

    def prepare(self) -> dict:
        """The first scene built; {"scene", "pid"} (the pid tells the supervisor of restarts)."""
        import os

        return {"scene": self.service.prepare(), "pid": os.getpid()}

    def run(self, trajectories: int | None) -> list[dict]:
        folder = self.service.spec.profile_dir
        if folder is None:
            return self.service.run(trajectories)
        # CPU profile of the flying thread (ray.profile_dir): thread_time, so the other
        # processes on the machine do not show up in it.
        import cProfile
        import os
        import time
        from pathlib import Path

        profile = cProfile.Profile(time.thread_time)
        try:
            return profile.runcall(self.service.run, trajectories)
        finally:
            Path(folder).mkdir(parents=True, exist_ok=True)
            profile.dump_stats(str(Path(folder) / f"explorer{self.service.explorer_id}_{os.getpid()}.prof"))

    @ray.method(enable_task_events=False)     # polled: no task events for the GCS to digest
    def progress(self) -> dict:
        return self.service.progress()

    @ray.method(enable_task_events=False)
    def finished(self, since: int = 0) -> tuple[int, list[dict]]:
        """(process id, summaries of the trajectories finished by this process after the first
        `since`): the supervisor asks only for new ones, and starts again at 0 after a restart."""
        import os

        return os.getpid(), list(self.service.finished[since:])

    def stop(self) -> bool:
        self.service.stop()
        return True

    def close(self) -> bool:
        self.service.close()
        return True


def remote_explorer(spec: ExplorerSpec, explorer_id: int, learner_name: str, placement: dict | None = None):
    """A restartable explorer actor handle; placement: {"num_gpus", "resources"} it asks Ray for
    (macarons_launch.devices.placement; None: neither)."""
    placement = placement or {}
    return ray.remote(ExplorerActor).options(num_cpus=0, num_gpus=placement.get("num_gpus", 0),
                                             resources=placement.get("resources") or None, max_restarts=-1,
                                             max_task_retries=0, max_concurrency=2).remote(spec, explorer_id,
                                                                                           learner_name)
