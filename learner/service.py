"""The learner as a long-running service: a training thread around Learner that replays the
memory as fast as the rate limiter allows, plus metrics (CSV, TensorBoard). Plain Python:
learner/actor.py makes it a Ray actor; task=replay and tests use it directly.
"""

from __future__ import annotations

import csv
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from macarons_config.safe_files import make_folder, open_file
from learner.checkpoint import LATEST
from learner.config import NETWORKS, LearnerConfig
from learner.learner import Learner, UpdateResult
from learner.replay import ReplaySettings, sampling_kinds
from memory_store.config import MemoryConfig


@dataclass(frozen=True)
class LearnerSpec:
    """Everything a learner process needs. memory_url: the Zarr memory; run_dir: where
    checkpoints/ and metrics/ go; memory: memory_store.config.MemoryConfig; threads: torch
    threads of the process; stop_when_caught_up: end once every owed update is done and no
    new step arrives (task=replay)."""

    config: LearnerConfig
    settings: ReplaySettings
    memory: MemoryConfig
    memory_url: str
    run_dir: str
    seed: int = 0
    threads: int = 1
    stop_when_caught_up: bool = False


class _CsvLog:
    """A CSV file appended to, its header written once: at creation, or again over an empty
    file (a learner killed before its first flush leaves one). A learner killed while its
    buffer was being written can leave a torn last row; it is cut off, so the next row does
    not glue onto it."""

    def __init__(self, path: Path, fields: tuple[str, ...]):
        self.path = path
        if path.exists():
            _cut_torn_row(path)
        fresh = not path.exists() or path.stat().st_size == 0
        self._file = open_file(path, "a", newline="")
        self._csv = csv.writer(self._file)
        if fresh:
            self._csv.writerow(fields)
            self._file.flush()

    def writerows(self, rows) -> None:
        self._csv.writerows(rows)

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _cut_torn_row(path: Path) -> None:
    """Truncate the file after its last newline (to nothing if it has none)."""
    with open_file(path, "r+b") as f:
        size = end = f.seek(0, 2)
        while end > 0:
            start = max(end - 4096, 0)
            f.seek(start)
            cut = f.read(end - start).rfind(b"\n")
            if cut >= 0:
                end = start + cut + 1
                break
            end = start
        if end != size:
            f.truncate(end)


class MetricsLog:
    """Appends one CSV row per update to <run_dir>/metrics/learner.csv, one row per replayed
    item to <run_dir>/metrics/replay.csv (what each update trained on; newest: 1 for the
    newest item of its explorer added to the uniform draws, 0 for a uniform draw; step: for
    depth the step that captured the target frame), and mirrors the losses to TensorBoard
    (<run_dir>/tensorboard/learner). Both files are flushed after every update (to the OS:
    a killed process loses no row; an update takes 0.05-3 s, a flush microseconds), so that
    learner.csv holds every update the checkpoint counts (and those done after it, which a
    restarted learner does and logs again)."""

    FIELDS = ("time", "network", "update", "loss", "seconds", "version", "inserts")
    REPLAY_FIELDS = ("network", "update", "explorer", "trajectory", "step", "newest")

    def __init__(self, run_dir: str | Path):
        folder = make_folder(Path(run_dir) / "metrics")
        self._updates = _CsvLog(folder / "learner.csv", self.FIELDS)
        self._replay = _CsvLog(folder / "replay.csv", self.REPLAY_FIELDS)
        self.path, self.replay_path = self._updates.path, self._replay.path
        try:
            from torch.utils.tensorboard import SummaryWriter

            self._board = SummaryWriter(str(make_folder(Path(run_dir) / "tensorboard" / "learner")))
        except ImportError:  # tensorboard is optional for the CSV to work
            self._board = None

    def log(self, result: UpdateResult, version: int, inserts: int) -> None:
        self._updates.writerows([[f"{time.time():.3f}", result.network, result.update,
                                  "" if result.loss is None else f"{result.loss:.6g}", f"{result.seconds:.4f}",
                                  version, inserts]])
        if result.items is not None:
            ids = result.items
            self._replay.writerows(
                [result.network, result.update, e, t, s, int(n)]
                for e, t, s, n in zip(ids.explorer_id.tolist(), ids.trajectory.tolist(), ids.step.tolist(),
                                      ids.newest.tolist()))
        if self._board is not None and result.loss is not None:
            self._board.add_scalar(f"loss/{result.network}", result.loss, result.update)
        self._updates.flush()
        self._replay.flush()

    def flush(self) -> None:
        self._updates.flush()
        self._replay.flush()
        if self._board is not None:
            self._board.flush()

    def close(self) -> None:
        self.flush()
        self._updates.close()
        self._replay.close()
        if self._board is not None:
            self._board.close()


class LearnerService:
    """Builds the Learner (restored from <run_dir>/checkpoints/latest.pt when there is one,
    else initialised on cube scenes and checkpointed as version 0) and trains it in a thread."""

    def __init__(self, spec: LearnerSpec):
        from memory_store import MemorySampler, MemoryStore

        torch.set_num_threads(spec.threads)
        self.spec = spec
        self.checkpoint_dir = Path(spec.run_dir) / "checkpoints"
        self.store = MemoryStore.open(spec.memory_url)
        self.learner = Learner(spec.config, spec.settings, None, seed=spec.seed,
                               checkpoint_dir=self.checkpoint_dir, on_update=self._logged)
        self.restored = self.learner.latest_checkpoint() is not None
        if self.restored:
            self.learner.restore(self.checkpoint_dir / LATEST)
        else:
            if spec.config.initial_weights is not None:
                # Weights that were initialised (or trained) already: no cube initialisation.
                self.learner.start_from(spec.config.initial_weights)
            elif not spec.config.replay.frozen:
                # Frozen replay keeps the weights as they are: no initialisation either.
                self.learner.initialise()
            self.learner.save()
        # A restarted learner must not redraw the batches it already trained on.
        sampler_seed = [spec.seed, self.learner.total_updates]
        # Replaying a finished memory (task=replay) acquires nothing new: adding each explorer's
        # last step to every batch would train on those few steps over and over.
        self.learner.sampler = MemorySampler.from_config(self.store, sampling_kinds(spec.settings.sources),
                                                         spec.memory, seed=hash(tuple(sampler_seed)) % 2**31,
                                                         with_newest=not spec.stop_when_caught_up)
        self.metrics = MetricsLog(spec.run_dir)
        self.inserts = 0
        self.waiting_s = 0.0
        self.caught_up = False
        self.error: str | None = None
        self.began = time.monotonic()
        self.cpu_at_start = time.process_time()
        self.updates_at_start = self.learner.total_updates
        self._lock = threading.Lock()
        self._inserts_lock = threading.Lock()
        self._inserts_read, self._inserts_read_at = 0, -1e9
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    def _logged(self, result: UpdateResult, learner: Learner) -> None:
        self.metrics.log(result, learner.version, self.inserts)

    # ---- control ------------------------------------------------------------------------------
    def start(self) -> bool:
        """Start the training thread (idempotent); True if it runs."""
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="learner", daemon=True)
                self._thread.start()
        return True

    def _run(self) -> None:
        from memory_store.errors import SampleTimeout

        if self.learner.limiter.frozen and not self.spec.stop_when_caught_up:
            # Nothing will ever be owed: no polling of the memory, which would take CPU
            # from the explorers (frozen runs are how exploration throughput is measured).
            self._stopping.wait()
            return
        try:
            idle_since = None
            while not self._stopping.is_set():
                self.inserts = self._inserted_steps()
                try:
                    with self._lock:
                        result = self._train_step()
                except SampleTimeout:
                    result = None            # not enough committed frames for a window yet
                if result is None:
                    began = time.monotonic()
                    idle_since = idle_since or began
                    if self.spec.stop_when_caught_up and began - idle_since > 1.0:
                        self.caught_up = True
                        return
                    self._stopping.wait(self.spec.config.wait_s)
                    self.waiting_s += time.monotonic() - began
                else:
                    idle_since = None
        except Exception as error:  # reported through status(); the supervisor stops the run
            import traceback

            self.error = f"{error!r}\n{traceback.format_exc()}"

    def _train_step(self) -> UpdateResult | None:
        """The update the rate limiter asks for, if any. The memory is scanned for kinds with
        no item yet only when some update is owed (the idle learner polls cheaply)."""
        learner = self.learner
        if learner.limiter.next_network(learner.updates, self.inserts) is None:
            return None
        return learner.train_step(self.inserts, self._unavailable())

    def _inserted_steps(self, max_age_s: float = 0.0) -> int:
        """Steps committed by all explorers: the memory's totals, read again when the last read
        is older than max_age_s (explorers ask every step; one read serves them all)."""
        now = time.monotonic()
        with self._inserts_lock:
            if now - self._inserts_read_at > max_age_s:
                self._inserts_read = self.learner.sampler.inserted_steps()
                self._inserts_read_at = now
            return self._inserts_read

    def _unavailable(self) -> set[str]:
        """Kinds with no item in the memory yet (a depth window needs m + 2 frames of one slot)."""
        from memory_store.batch import item_count

        sampler = self.learner.sampler
        views = sampler.committed_views()
        frames = self.store.settings.frames_per_step
        return {name for name, kind in sampler.kinds.items()
                if not any(item_count(kind, v.committed, frames) > 0 for v in views)}

    def stop(self) -> dict:
        """Stop training, write the final checkpoint, return the summary."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            path = self.learner.save()
        self.learner.sampler.close()
        self.metrics.close()
        summary = self.status()
        summary["checkpoint"] = str(path)
        return summary

    # ---- reporting ------------------------------------------------------------------------------
    def status(self) -> dict:
        learner = self.learner
        elapsed = max(time.monotonic() - self.began, 1e-9)
        # Fresh, not the training thread's last look: it may be busy in a long update.
        self.inserts = max(self.inserts, self._inserted_steps(max_age_s=self.spec.config.wait_s))
        return {
            "version": learner.version, "updates": dict(learner.updates), "total_updates": learner.total_updates,
            "last_loss": dict(learner.last_loss), "inserts": int(self.inserts),
            "lag": learner.limiter.lag(learner.updates, self.inserts),
            "may_insert": learner.explorers_may_insert(self.inserts),
            "updates_per_s": (learner.total_updates - self.updates_at_start) / elapsed,
            "waiting_s": self.waiting_s, "started": self._thread is not None,
            "cpu_s": time.process_time() - self.cpu_at_start,
            "caught_up": self.caught_up, "restored": self.restored, "error": self.error,
            "pid": os.getpid(),
            # Items the sampler refused because a chunk was missing or damaged (each logged once).
            "memory_refused": learner.sampler.refused.summary(),
        }

    def weights(self) -> tuple[int, dict]:
        with self._lock:
            return self.learner.version, self.learner.weights()


__all__ = ["LearnerSpec", "LearnerService", "MetricsLog", "NETWORKS"]
