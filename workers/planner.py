"""The MACARONS next-best-view planner behind the Policy interface the evaluation flies
(macarons_contracts.policy).

Frozen weights, RGB and poses only (``macarons``), or the same planner fed the
renderer's depth instead of the depth network (``macarons_perfect_depth``, the
paper's MACARONS-NBV / perfect-depth ablation). Each has an untrained control
(``macarons_untrained``, ``macarons_perfect_depth_untrained``): the same planner with
freshly initialised networks seeded by the evaluation seed, which is what a training run
with that seed starts from; the difference between the two is what learning adds (the
planner's built-in priors, such as preferring unvisited poses, are in both). At each decision it perceives
the frames flown through since the last one (depth, back-projection into S_t,
carving and camera histories), then scores the unvisited candidates with the
occupancy and coverage networks in one batched call and takes the argmax.

First decision: the evaluation runner shows only the start frame, which has no
earlier frame to be a depth source, so the network planner decides the first
move from an empty surface (uniform draws from the untrained occupancy); the
start frame then serves as a source for the next frames' depth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from macarons_contracts.planners import LearnedPlanners
from macarons_contracts.policy import Observation, Policy
from models.config import ModelsConfig
from models.networks import Networks
from scenes.types import Box
from workers.config import ExplorerConfig
from workers.depth_source import GroundTruthDepth, NetworkDepth
from workers.reconstruction import Reconstruction, choose_best, normalised_pose, unvisited_first

# name -> (perfect depth, trained weights)
LEARNED_VARIANTS = {"macarons": (False, True), "macarons_perfect_depth": (True, True),
                    "macarons_untrained": (False, False), "macarons_perfect_depth_untrained": (True, False)}
LEARNED_POLICIES = tuple(LEARNED_VARIANTS)


@dataclass(frozen=True)
class PlannerSettings(LearnedPlanners):
    """What the learned planners need besides the evaluation config; the evaluation's
    macarons_contracts.planners.LearnedPlanners (the launch layer hands it PlannerSettings.from_cfg).

    explorer, models: the room configs; weights: the weights file of the trained variants
    (None when only untrained ones are asked for); seed: of the untrained variants' fresh
    networks; preset: the configured preset's name (named when a file does not fit it).
    """

    explorer: ExplorerConfig
    models: ModelsConfig
    weights: str | None = None
    seed: int = 0
    preset: str | None = None

    @classmethod
    def from_cfg(cls, cfg: Mapping[str, Any], weights: str | None, seed: int) -> "PlannerSettings":
        preset = cfg.get("preset_name")
        return cls(ExplorerConfig.from_cfg(cfg), ModelsConfig.from_cfg(cfg), weights, int(seed),
                   None if preset is None else str(preset))

    def as_dict(self) -> dict:
        from dataclasses import asdict
        return {"explorer": self.explorer.as_dict(), "models": asdict(self.models),
                "weights": self.weights, "seed": self.seed, "preset": self.preset}

    def with_weights(self, path: str) -> "PlannerSettings":
        from dataclasses import replace
        return replace(self, weights=path)

    def policy(self, name: str, max_frames: int) -> "MacaronsPlanner":
        """A fresh planner for the learned policy `name` (one of LEARNED_VARIANTS)."""
        if name not in LEARNED_VARIANTS:
            raise ValueError(f"unknown learned policy {name!r}")
        perfect_depth, trained = LEARNED_VARIANTS[name]
        return MacaronsPlanner(self.explorer, self.models, planner_networks(self, trained),
                               perfect_depth=perfect_depth, max_frames=max_frames, name=name)


class MacaronsPlanner(Policy):
    """The learned planner; perfect_depth: ground-truth depth replaces the depth network.

    max_frames bounds the frames of one trajectory (sizes S_t's buffer).
    """

    needs_frames = True

    def __init__(self, explorer: ExplorerConfig, models: ModelsConfig, networks: Networks,
                 perfect_depth: bool = False, max_frames: int | None = None, name: str | None = None):
        self.explorer = explorer
        self.models = models
        self.networks = networks.eval()
        self.perfect_depth = bool(perfect_depth)
        self.name = name or ("macarons_perfect_depth" if perfect_depth else "macarons")
        self.uses_ground_truth = self.perfect_depth
        self.max_frames = max_frames
        self.box: Box | None = None
        self.seed = 0
        self.reconstruction: Reconstruction | None = None
        self.rng = np.random.default_rng(0)

    def reset(self, box: Box, seed: int) -> None:
        self.box = box
        self.seed = int(seed)
        self.reconstruction = None
        self.rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0xB07]))

    def choose(self, observation: Observation, candidates: np.ndarray) -> int:
        if self.box is None:
            raise RuntimeError("reset() must be called before choose()")
        recon = self.reconstruction
        if recon is None:
            source = GroundTruthDepth() if self.perfect_depth else NetworkDepth(self.networks.depth)
            recon = self.reconstruction = Reconstruction(
                self.box, observation.K, observation.height, observation.width, self.explorer,
                self.models, self.networks, source, self.seed, max_frames=self.max_frames)
        if not observation.frames:
            raise ValueError("the MACARONS planner needs the frames flown through (needs_frames)")
        perceived = [recon.perceive(frame) for frame in observation.frames]
        recon.integrate(perceived)
        recon.refill(everything=observation.step % self.explorer.refill_every == 0)
        current = normalised_pose(observation.frames[-1].world_T_cam, recon.scale)
        candidates = np.asarray(candidates, dtype=np.int64)
        pool = unvisited_first(candidates, observation.visited)
        poses = observation.candidate_world_T_cam[np.isin(candidates, pool)]
        occupancy, features = recon.occupancy(current)
        gains = recon.gains(current, normalised_pose(poses, recon.scale), occupancy, features)
        return choose_best(pool, gains, self.rng)


_NETWORKS: dict = {}


def planner_networks(settings: PlannerSettings, trained: bool = True) -> Networks:
    """The planner's networks, loaded (trained) or initialised (untrained, seeded) once per
    settings and reused by every trajectory, on explorer.device. The evaluation announces which
    (evaluation/task.py)."""
    from models.device import resolve_device

    device = resolve_device(settings.explorer.device)
    key = (trained, settings.weights if trained else None, settings.seed, repr(settings.models), str(device))
    if key not in _NETWORKS:
        if not trained:
            nets = Networks.fresh(settings.models, settings.seed)
        elif settings.weights is None:
            raise ValueError("a trained learned policy needs a weights file (PlannerSettings.weights)")
        else:
            nets = Networks.load(settings.weights, settings.models, settings.preset)
        # The planners fly where the explorers would (explorer.device).
        _NETWORKS[key] = nets.to(device)
    return _NETWORKS[key]


def make_planner(name: str, config) -> MacaronsPlanner:
    """A fresh planner for evaluation (config: evaluation.config.EvaluationConfig with `planner`)."""
    if name not in LEARNED_VARIANTS:
        raise ValueError(f"unknown learned policy {name!r}")
    settings = config.planner
    if settings is None:
        raise ValueError(f"policy {name!r} needs the planner settings (EvaluationConfig.planner)")
    return settings.policy(name, max_frames=1 + config.steps * config.frames_per_step)
