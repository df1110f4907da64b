"""The learner: memory-replay updates of the three networks, rate-limited against inserts,
with versioned weights and atomic checkpoints. Plain class, no Ray (learner/actor.py wraps it).
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from learner.checkpoint import LATEST, load_checkpoint, plain, save_checkpoint
from learner.config import NETWORKS, LearnerConfig
from learner.distant_cameras import DistantCameraCache
from learner.hint_cache import HintCache
from learner.initialisation import cube_histories, cube_scene
from learner.rate_limiter import SamplesPerInsert
from learner.replay import LOSSES, ReplaySettings, depth_replay_loss, newest_occupancy_targets, with_arrays
from learner.schedule import make_optimiser
from memory_store.batch import BatchIds
from models.candidate_gains import candidate_gains
from models.coverage_net import coverage_loss
from models.device import resolve_device, to_cpu
from models.networks import Networks
from models.view_inputs import view_inputs


@dataclass(frozen=True)
class UpdateResult:
    """network: which one was updated; update: its update count after it; loss: the
    replay loss (None when the batch had nothing to supervise); seconds: wall time;
    items: where the batch's items came from (memory_store.BatchIds, (B,) each)."""

    network: str
    update: int
    loss: float | None
    seconds: float
    items: BatchIds | None = None


class Learner:
    """Replays the memory to train depth, occupancy and coverage networks.

    sampler: a memory_store.MemorySampler with the kinds of learner.replay.sampling_kinds
    (None: no memory, e.g. initialisation only). checkpoint_dir: where checkpoints go
    (None: never written). on_update(result, learner): called after every update.
    """

    def __init__(self, config: LearnerConfig, settings: ReplaySettings, sampler=None, seed: int = 0,
                 checkpoint_dir: str | Path | None = None, on_update=None):
        self.config = config
        self.settings = settings
        self.sampler = sampler
        self.seed = int(seed)
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        self.on_update = on_update
        # learner.device: networks (hence optimiser states), replay tensors and the generator.
        self.device = resolve_device(config.device)
        self.networks = Networks.fresh(settings.models, seed).to(self.device)
        for name in NETWORKS:
            getattr(self.networks, name).train()
        self.optimisers, self.schedulers = {}, {}
        for name in NETWORKS:
            self.optimisers[name], self.schedulers[name] = make_optimiser(
                getattr(self.networks, name), config.lr[name], config.weight_decay, config.warmup_steps)
        self.limiter = SamplesPerInsert({n: config.replay.ratio(n) for n in NETWORKS}, config.tolerance)
        self.updates = {name: 0 for name in NETWORKS}
        self.last_loss = {name: None for name in NETWORKS}
        self.version = 0
        self.initialised = False
        self.started_from: str | None = None
        # The bytes of that file, so that an export can tell the file now at the path is the one.
        self.started_from_sha256: str | None = None
        self.generator = torch.Generator(device=self.device).manual_seed(
            int(np.random.SeedSequence([self.seed, 7]).generate_state(1)[0]))
        self.rng = np.random.default_rng([self.seed, 11])
        self._distant: DistantCameraCache | None = None
        self._hints: HintCache | None = None
        self._hints_store = None

    # ---- counters ---------------------------------------------------------------------------
    @property
    def total_updates(self) -> int:
        return int(sum(self.updates.values()))

    # ---- initialisation ---------------------------------------------------------------------
    def initialise(self) -> list[tuple[float, float]]:
        """The appendix's initialisation: config.initialisation.iterations of one occupancy and
        one coverage update on a fresh cube scene with perfect data. Returns the (occupancy,
        coverage) losses. Not counted as replay updates; done once per run."""
        init = self.config.initialisation
        settings, history_cfg = self.settings, self.settings.models.history
        K = np.asarray(settings.K, dtype=np.float64)
        losses = []
        optimisers = {name: torch.optim.AdamW(getattr(self.networks, name).parameters(), lr=init.lr,
                                              weight_decay=self.config.weight_decay)
                      for name in ("occupancy", "coverage")}
        for _ in range(init.iterations):
            scene = cube_scene(init, K, settings.height, settings.width, settings.sensor_range, self.rng)
            history = cube_histories(scene, history_cfg.elevation_bins, history_cfg.azimuth_bins)
            cam_T_world = np.linalg.inv(scene.world_T_cam[0])
            inputs = view_inputs(cam_T_world, scene.proxies, history, history_cfg, surface=scene.surface,
                                 device=self.device)
            proxies, surface, features = inputs.query, inputs.surface, inputs.features
            target = torch.from_numpy(scene.occupied.astype(np.float32)).to(self.device)
            predicted = self.networks.occupancy(proxies[None], surface[None],
                                                torch.tensor([len(surface)], device=self.device), features[None])[0]
            occupancy_loss = torch.mean((predicted - target) ** 2)
            _minimise(optimisers["occupancy"], occupancy_loss)
            view_T_cameras = torch.from_numpy((cam_T_world @ scene.world_T_cam).astype(np.float32)).to(self.device)
            gains = candidate_gains(self.networks.coverage, proxies, target, features, view_T_cameras,
                                    torch.from_numpy(K.astype(np.float32)).to(self.device), settings.height,
                                    settings.width, self.generator, max_depth=settings.sensor_range).gains
            cover = coverage_loss(gains[None], torch.from_numpy(scene.coverage_target).to(self.device)[None])
            _minimise(optimisers["coverage"], cover)
            losses.append((float(occupancy_loss.detach()), float(cover.detach())))
        self.initialised = True
        return losses

    def start_from(self, path: str | Path) -> None:
        """Start the three networks from a weights file or checkpoint (learner.initial_weights)
        instead of fresh weights and the cube initialisation; optimisers and counters stay fresh."""
        loaded = Networks.load(path, self.settings.models)
        for name in NETWORKS:
            getattr(self.networks, name).load_state_dict(getattr(loaded, name).state_dict())
        from scenes.identity import file_sha256

        self.initialised = True
        self.started_from = str(path)
        self.started_from_sha256 = file_sha256(path)

    # ---- replay -----------------------------------------------------------------------------
    def _step(self, name: str, loss: torch.Tensor) -> None:
        _minimise(self.optimisers[name], loss)
        self.schedulers[name].step()

    def update(self, name: str) -> UpdateResult:
        """One replay update of network `name` on a batch from the memory."""
        if self.sampler is None:
            raise RuntimeError("this learner has no memory to replay")
        began = time.perf_counter()
        batch = self.sampler.sample(name, self.config.batch[name])
        if name == "occupancy":
            batch = with_arrays(batch, query_occupancy=newest_occupancy_targets(self.sampler.store, batch))
        elif name == "coverage" and self.settings.distant_steps:
            batch = self._distant_cameras().with_distant_cameras(batch)
        if name == "depth":
            loss = depth_replay_loss(self.networks.depth, batch, self.settings, self.generator, self._hint_cache())
        else:
            loss = LOSSES[name](getattr(self.networks, name), batch, self.settings, self.generator)
        if loss is not None:
            self._step(name, loss)
        else:
            # Nothing to supervise in this batch: the update is spent (the limiter counts it)
            # but the schedule does not advance.
            pass
        self.updates[name] += 1
        value = None if loss is None else float(loss.detach())
        self.last_loss[name] = value if value is not None else self.last_loss[name]
        result = UpdateResult(name, self.updates[name], value, time.perf_counter() - began, batch.ids)
        total = self.total_updates
        if total % self.config.publish_every == 0:
            self.version += 1
        if self.checkpoint_dir is not None and total % self.config.checkpoint_every == 0:
            self.save()
        if self.on_update is not None:
            self.on_update(result, self)
        return result

    def _distant_cameras(self) -> DistantCameraCache:
        # Built on first use: the sampler (hence the store) is set after construction.
        if self._distant is None or self._distant.store is not self.sampler.store:
            self._distant = DistantCameraCache(self.sampler.store, self.settings.distant_steps, self.settings.epsilon)
        return self._distant

    def _hint_cache(self) -> HintCache | None:
        """The Depth Hints of the windows replayed so far (None: no hints, or learner.hint_cache_mb
        0); a new one for a new store, whose items may have the same ids."""
        if not (self.settings.models.depth.hint_planes and self.config.hint_cache_mb):
            return None
        if self._hints is None or self._hints_store is not self.sampler.store:
            settings, budget = self.settings, self.config.hint_cache_mb << 20
            self._hints = HintCache(settings.models.depth, settings.K, settings.sources, budget)
            self._hints_store = self.sampler.store
        return self._hints

    def train_step(self, inserts: int, unavailable=()) -> UpdateResult | None:
        """The update the rate limiter asks for given `inserts` steps, or None if the
        learner is ahead of the data (the caller waits). `unavailable`: networks whose
        kind has no item in the memory yet."""
        name = self.limiter.next_network(self.updates, inserts, unavailable)
        return None if name is None else self.update(name)

    def explorers_may_insert(self, inserts: int) -> bool:
        return self.limiter.explorers_may_insert(self.updates, inserts)

    # ---- weights and checkpoints ------------------------------------------------------------
    def weights(self) -> dict:
        """CPU copies of the three state dicts (safe to hand out while training goes on): what is
        published to the explorers and checkpointed, whatever learner.device is."""
        return {name: to_cpu(getattr(self.networks, name).state_dict()) for name in NETWORKS}

    def state(self) -> dict:
        return {
            "models": self.weights(),
            "optimisers": {n: to_cpu(o.state_dict()) for n, o in self.optimisers.items()},
            "schedulers": {n: s.state_dict() for n, s in self.schedulers.items()},
            "updates": dict(self.updates), "version": self.version, "initialised": self.initialised,
            "last_loss": dict(self.last_loss), "seed": self.seed,
            # The training track, so that weights exported from this checkpoint say how they
            # were trained and a run of another track refuses to continue it (macarons_launch/training.py).
            "track": self.config.track,
            "started_from": self.started_from, "started_from_sha256": self.started_from_sha256,
            # Tensors and plain data only: checkpoints are read with weights_only=True.
            "rng": {"torch": torch.get_rng_state(), "generator": self.generator.get_state(),
                    "numpy": plain(self.rng.bit_generator.state), "python": plain(random.getstate())},
        }

    def save(self, path: str | Path | None = None) -> Path:
        """Atomic checkpoint: to `path`, else <checkpoint_dir>/latest.pt."""
        if path is None:
            if self.checkpoint_dir is None:
                raise RuntimeError("no checkpoint_dir and no path given")
            path = self.checkpoint_dir / LATEST
        return save_checkpoint(self.state(), path)

    def restore(self, path: str | Path) -> None:
        """Continue from a checkpoint: weights, optimisers, schedules, counters, RNGs, version."""
        state = load_checkpoint(path)
        for name in NETWORKS:
            getattr(self.networks, name).load_state_dict(state["models"][name])
            self.optimisers[name].load_state_dict(state["optimisers"][name])
            self.schedulers[name].load_state_dict(state["schedulers"][name])
        self.updates = {name: int(state["updates"][name]) for name in NETWORKS}
        self.version = int(state["version"])
        self.initialised = bool(state["initialised"])
        self.started_from = state.get("started_from")
        self.started_from_sha256 = state.get("started_from_sha256")
        self.last_loss = dict(state["last_loss"])
        torch.set_rng_state(state["rng"]["torch"])
        self._restore_generator(state["rng"]["generator"])
        self.rng.bit_generator.state = state["rng"]["numpy"]
        random.setstate(state["rng"]["python"])

    def _restore_generator(self, saved: torch.Tensor) -> None:
        """The generator's saved state; a state saved on another kind of device (a CPU run resumed
        on a GPU: CUDA generators keep another state) cannot be set, so the generator is seeded
        from (seed, updates done) instead: deterministic, but not the stream the run would have had."""
        try:
            self.generator.set_state(saved)
        except RuntimeError:
            self.generator.manual_seed(int(np.random.SeedSequence([self.seed, 7, self.total_updates])
                                           .generate_state(1)[0]))

    def latest_checkpoint(self) -> Path | None:
        if self.checkpoint_dir is None:
            return None
        path = self.checkpoint_dir / LATEST
        return path if path.is_file() else None


def _minimise(optimiser: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    optimiser.step()
