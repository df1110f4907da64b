"""An explorer as a long-running service: trajectories one after the other on its share of
the scenes, writing the memory, pulling newer weights every step and waiting on the learner's
rate limiter. Plain Python: workers/actor.py makes it a Ray actor.

Scenes are dealt round-robin (explorer i gets scenes i, i + W, i + 2W, ...; one of them when
there are fewer scenes than explorers) and a new trajectory starts after `explorer.steps`
steps, on the next scene of the share. Trajectory k of explorer i is seeded by
(seed, i, k) and starts at a pose drawn from that seed among the scene's valid poses, never one
of the evaluation's start poses (Scene.training_start), so a restarted explorer goes on where
the memory says it stopped, from the same start.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from macarons_config.safe_files import write_new
from macarons_contracts.ground_truth import GroundTruthLog
from memory_store.config import MemoryConfig
from models.config import ModelsConfig
from scenes.config import ScenesConfig
from workers.config import ExplorerConfig


@dataclass(frozen=True)
class ExplorerSpec:
    """explorer, models, memory, scenes: the rooms' typed configs; run_dir: the run folder;
    ground_truth: what each trajectory logs from ground truth, never trains on (its coverage
    curve, its learning diagnostics), built by the launch layer
    (macarons_contracts.ground_truth.GroundTruthLog; None: nothing); fault: {"explorer",
    "after_steps"} makes that explorer's process exit once (tests); threads: torch threads of
    the process; profile_dir: where the actor writes a cProfile of each run() (None: no
    profile)."""

    explorer: ExplorerConfig
    models: ModelsConfig
    memory: MemoryConfig
    scenes: ScenesConfig
    memory_url: str
    run_dir: str
    workers: int
    seed: int = 0
    ground_truth: GroundTruthLog | None = None
    threads: int = 1
    fault: dict | None = None
    profile_dir: str | None = None


class StopRequested(Exception):
    """Raised from the step hook to end the current trajectory when the run stops."""


def trajectory_seed(seed: int, explorer_id: int, number: int) -> int:
    """The seed of trajectory `number` of explorer `explorer_id` in a run seeded by `seed`."""
    return int(np.random.SeedSequence([seed, explorer_id, number]).generate_state(1)[0])


def start_seed(trajectory_seed: int) -> int:
    """The seed of a trajectory's start draw: its own stream, so the start is not correlated
    with the flight's other draws."""
    return int(np.random.SeedSequence([trajectory_seed, 1]).generate_state(1)[0])


def scene_share(n_scenes: int, workers: int, explorer_id: int) -> list[int]:
    """Scene indices of explorer `explorer_id`, round-robin."""
    share = list(range(explorer_id, n_scenes, workers))
    return share or [explorer_id % n_scenes]


class ExplorerService:
    """link: an object with status() -> dict (version, may_insert) and weights(version) ->
    (version, state dicts), the way to the learner (a Ray handle wrapper or a local learner)."""

    def __init__(self, spec: ExplorerSpec, explorer_id: int, link):
        from memory_store import MemoryStore, MemoryWriter
        from workers.explorer import Explorer
        from models.networks import Networks

        torch.set_num_threads(spec.threads)
        self.spec, self.explorer_id, self.link = spec, int(explorer_id), link
        self.share = scene_share(len(spec.scenes.scenes), spec.workers, self.explorer_id)
        self._scenes: dict[int, object] = {}
        self.store = MemoryStore.open(spec.memory_url)
        self.writer = MemoryWriter.from_config(self.store, self.explorer_id, spec.memory)
        from models.device import resolve_device

        # Fresh weights are drawn on the CPU (the same on every device), then moved; the
        # learner's weights arrive as CPU tensors and load_state_dict copies them over.
        networks = Networks.fresh(spec.models, spec.seed).to(resolve_device(spec.explorer.device))
        # The track decides the depth source: the network (rgb) or the renderer (perfect_depth).
        self.explorer = Explorer(spec.explorer, spec.models, networks, self.explorer_id, self.writer,
                                 depth=spec.explorer.depth, on_step=self._on_step)
        self.versions_used: set[int] = set()
        self.pull_failures = 0
        self.steps = 0
        self.wait_s = 0.0
        self.began = time.monotonic()
        self.current = {"scene": None, "trajectory": None, "step": 0}
        self.finished: list[dict] = []
        self._diagnostics = None            # the trajectory's TrajectoryDiagnostics, for progress()
        self._stopping = False
        self._pull_weights(force=True)

    # ---- learner link ---------------------------------------------------------------------------
    def _status(self) -> dict:
        """The learner's status; retried while it restarts."""
        while True:
            try:
                return self.link.status()
            except Exception:  # the learner is restarting: wait for it
                if self._stopping:
                    raise StopRequested() from None
                time.sleep(0.5)

    def _pull_weights(self, force: bool = False, status: dict | None = None) -> dict:
        status = status or self._status()
        if force or status["version"] > self.explorer.weights_version:
            try:
                version, weights = self.link.weights()
            except Exception as error:             # learner gone meanwhile: next step
                self.pull_failures += 1
                print(f"explorer {self.explorer_id}: could not fetch weights: {error!r}", file=sys.stderr)
                return status
            if force or version > self.explorer.weights_version:
                self.explorer.load_weights(weights, version)
        self.versions_used.add(self.explorer.weights_version)
        return status

    def _on_step(self, record) -> None:
        self.steps += 1
        self.current["step"] = record.step + 1
        self.versions_used.add(int(record.weights_version))
        fault = self.spec.fault
        if fault and int(fault.get("explorer", -1)) == self.explorer_id and self.steps == int(fault["after_steps"]):
            marker = Path(self.spec.run_dir) / f".fault_explorer_{self.explorer_id}"
            if not marker.exists() and not marker.is_symlink():
                write_new(marker, "killed once by fault injection\n")     # never through a link
                os._exit(17)
        if self._stopping:
            raise StopRequested()
        status = self._status()
        began = time.monotonic()
        waited = False
        while not status["may_insert"]:
            if self._stopping:
                raise StopRequested()
            time.sleep(0.05)
            status = self._status()
            waited = True
        self.wait_s += time.monotonic() - began
        # After a wait the learner has caught up: fly the next step with its newest weights.
        self._pull_weights(status=self._status() if waited else status)

    # ---- trajectories ---------------------------------------------------------------------------
    def _scene(self, index: int):
        if index not in self._scenes:
            from scenes.scene import build_scene, scene_mesh_for

            config = self.spec.scenes.scenes[index]
            self._scenes = {index: build_scene(scene_mesh_for(config), config, self.spec.scenes.camera, config.name)}
        return self._scenes[index]

    def prepare(self) -> str:
        """Build the scene of the next trajectory now (run() would build it first thing), so
        that explorers started together also fly together; returns the scene's name."""
        number = self.writer.next_trajectory
        return self._scene(self.share[number % len(self.share)]).name

    def run(self, trajectories: int | None) -> list[dict]:
        """Fly `trajectories` trajectories (None: until stop()); returns their summaries."""
        done = []
        while (trajectories is None or len(done) < trajectories) and not self._stopping:
            number = self.writer.next_trajectory
            scene_index = self.share[number % len(self.share)]
            scene = self._scene(scene_index)
            seed = trajectory_seed(self.spec.seed, self.explorer_id, number)
            start = scene.training_start(start_seed(seed))
            self.current = {"scene": scene.name, "trajectory": number, "step": 0}
            began, steps_before, wait_before = time.monotonic(), self.steps, self.wait_s
            cpu_before, thread_cpu_before, began_at = time.process_time(), time.thread_time(), time.time()
            versions_before = set(self.versions_used)
            self.versions_used = set()
            ground_truth = self.spec.ground_truth
            self._diagnostics = None if ground_truth is None else ground_truth.diagnostics(scene, scene_index)
            try:
                result = self.explorer.run(scene, start, seed, trajectory=number, diagnostics=self._diagnostics)
            except StopRequested:
                self.writer.flush()
                self.versions_used |= versions_before
                break
            seconds = time.monotonic() - began
            summary = {"explorer": self.explorer_id, "trajectory": number, "scene": scene.name,
                       "scene_index": scene_index, "start_pose": start, "seed": seed,
                       "steps": self.steps - steps_before, "seconds": seconds,
                       "steps_per_s": (self.steps - steps_before) / max(seconds, 1e-9),
                       "wait_s": self.wait_s - wait_before,
                       # CPU seconds of the whole process (writer threads included) and of the
                       # flying thread alone: per step, robust to other load on the machine.
                       "cpu_s": time.process_time() - cpu_before,
                       "thread_cpu_s": time.thread_time() - thread_cpu_before,
                       "began_at": began_at, "ended_at": time.time(),
                       "weights_versions": sorted(self.versions_used),
                       "pose_indices": result.pose_indices.tolist(),
                       "diagnostics_s": result.timings["diagnostics"]}
            self.versions_used |= versions_before
            if ground_truth is not None:
                summary.update(ground_truth.summary(scene, scene_index, result.pose_indices, result.diagnostics))
            self.finished.append(summary)
            done.append(summary)
        self.writer.flush()
        return done

    # ---- control and reporting --------------------------------------------------------------------
    def stop(self) -> None:
        self._stopping = True

    def progress(self) -> dict:
        elapsed = max(time.monotonic() - self.began, 1e-9)
        return {"explorer": self.explorer_id, **self.current, "steps_total": self.steps,
                "steps_per_s": self.steps / elapsed, "version": self.explorer.weights_version,
                "versions_used": sorted(self.versions_used), "wait_s": self.wait_s,
                "finished": len(self.finished), "pull_failures": self.pull_failures, "pid": os.getpid(),
                # The running learning diagnostics of the trajectory in flight (the last one's between two).
                "diagnostics": None if self._diagnostics is None else self._diagnostics.values()}

    def close(self) -> None:
        self.writer.close()
