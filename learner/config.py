"""Typed, validated configuration of the learner (`learner:` section, `replay:` group, `budget`).

Built once in the launch layer from plain dicts; nothing here reads Hydra.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from macarons_config.devices import parse_device
from macarons_config.readers import Section, fraction, integer, number, text
from models.config import NETWORK_NAMES

NETWORKS = NETWORK_NAMES


def _per_network(d, section: str, default: Mapping, read, **bounds) -> dict:
    d = Section(d, section, NETWORKS)
    return {name: d.read(read, name, default[name], **bounds) for name in NETWORKS}


@dataclass(frozen=True)
class ReplayConfig:
    """Memory-replay updates per inserted NBV step, per network (paper: 5 / 1 / 1).

    A count of 0 freezes that network; all 0: frozen weights, explorers never wait.
    """

    depth: int = 5
    occupancy: int = 1
    coverage: int = 1

    @classmethod
    def from_dict(cls, d) -> "ReplayConfig":
        d = Section(d, "replay", NETWORKS)
        return cls(**{n: d.integer(n, getattr(cls, n), minimum=0) for n in NETWORKS})

    def ratio(self, name: str) -> int:
        return int(getattr(self, name))

    @property
    def frozen(self) -> bool:
        return all(self.ratio(n) == 0 for n in NETWORKS)


@dataclass(frozen=True)
class AugmentationConfig:
    """Colour jitter ranges (brightness, contrast, saturation +-; hue +- in turns), the
    probability of mirroring a replayed item (image flip + consistent scene mirror) and the
    probability of turning its 3D inputs about the scene's up axis by a uniform angle."""

    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.1
    mirror_probability: float = 0.5
    rotation_probability: float = 0.5

    @classmethod
    def from_dict(cls, d) -> "AugmentationConfig":
        section = "learner.augmentation"
        d = Section(d, section, ("brightness", "contrast", "saturation", "hue", "mirror_probability",
                                 "rotation_probability"))
        return cls(brightness=d.number("brightness", 0.2, 0, 1),
                   contrast=d.number("contrast", 0.2, 0, 1),
                   saturation=d.number("saturation", 0.2, 0, 1),
                   hue=d.number("hue", 0.1, 0, 0.5),
                   mirror_probability=d.number("mirror_probability", 0.5, 0, 1),
                   rotation_probability=d.number("rotation_probability", 0.5, 0, 1))


@dataclass(frozen=True)
class InitialisationConfig:
    """The appendix's short initialisation on procedurally generated cube meshes with
    perfect occupancy and coverage targets (0 iterations: skipped), with its own AdamW
    at learning rate `lr` (the replay optimisers start fresh after it)."""

    iterations: int = 100
    cubes: int = 4
    surface_points: int = 2000
    proxies: int = 2000
    cameras: int = 4
    lr: float = 1e-3

    @classmethod
    def from_dict(cls, d) -> "InitialisationConfig":
        section = "learner.initialisation"
        d = Section(d, section, ("iterations", "cubes", "surface_points", "proxies", "cameras", "lr"))
        return cls(iterations=d.integer("iterations", 100, 0),
                   cubes=d.integer("cubes", 4, 1),
                   surface_points=d.integer("surface_points", 2000, 16),
                   proxies=d.integer("proxies", 2000, 16),
                   cameras=d.integer("cameras", 4, 2),
                   lr=d.number("lr", 1e-3, 0, low_open=True))


@dataclass(frozen=True)
class LearnerConfig:
    """The learner.

    replay: updates per insert per network (`replay:` group).
    lr, batch: per network (AdamW learning rate; items per update: depth frames, steps).
    weight_decay: AdamW's; warmup_steps: linear warm-up of each network's lr (paper 200).
    tolerance: inserts the learner may lag behind its replay target before explorers wait.
    publish_every: updates (all networks together) between two weights versions.
    checkpoint_every: updates between two checkpoints (also one at shutdown).
    wait_s: how long the learner sleeps when it is ahead of the data.
    track: the training track (top-level `track`, macarons_contracts.tracks.TRACKS). In
      `perfect_depth` the explorers perceive the renderer's depth, so the depth network has
      nothing to learn for them: replay.depth is forced to 0 (it keeps its initial weights),
      and the run's updates go to occupancy and coverage only.
    coverage_distant_steps: K, the coverage replay adds the pose frames of steps t - K .. t + K of
      the item's trajectory as distant cameras with gains recounted against S_t
      (learner.distant_cameras); 0: the step's own cameras only (the paper's main setup). K > 0
      needs `explorer.coverage_proxies: all`.
    initial_weights: a weights file (models/weights_file.py) or learner checkpoint the three
      networks start from instead of a fresh initialisation; None: fresh networks and the cube
      initialisation. A run that resumes from its own checkpoint ignores it. This is how the
      shipped depth network rides along a perfect-depth run, and how a run fine-tunes weights.
    fresh_on_resume: a resume whose checkpoints/latest.pt is missing or cannot be read starts the
      learner fresh (from initial_weights, or new networks) instead of being refused. Read by the
      launch only, for the one session whose command sets it: a readable checkpoint is always
      continued, and a resume without it is refused again.
    max_refused_share: the largest share of the learner's item reads that may be refused as
      damaged (memory_store.integrity.RefusedItems: refusals / (refusals + accepted)); a run whose
      learner refused more ends with a non-zero exit status, the counts and the first items
      named (read by the launch only).
    hint_cache_mb: the most the learner keeps of swept Depth Hints, one per replayed stored window
      (learner/hint_cache.py; about 72 kB a window at 160 x 90), in MiB; 0: every replay sweeps
      its hints again (the same hints, slower).
    device: where the networks, optimiser states, replay tensors and the learner's generator
      live: "auto" (CUDA when torch sees a GPU in the learner's process), "cpu", "cuda" or
      "cuda:N" (models.device). Checkpoints and published weights hold CPU tensors.
    """

    replay: ReplayConfig
    lr: Mapping[str, float]
    batch: Mapping[str, int]
    weight_decay: float
    warmup_steps: int
    tolerance: float
    publish_every: int
    checkpoint_every: int
    augmentation: AugmentationConfig
    initialisation: InitialisationConfig
    wait_s: float = 0.05
    track: str = "rgb"
    initial_weights: str | None = None
    coverage_distant_steps: int = 0
    fresh_on_resume: bool = False
    max_refused_share: float = 0.1
    hint_cache_mb: int = 512
    device: str = "auto"

    @classmethod
    def from_dict(cls, d, replay=None, track=None) -> "LearnerConfig":
        from macarons_contracts.tracks import parse_track

        section = "learner"
        track = parse_track(track)
        replay = ReplayConfig.from_dict(replay)
        if track == "perfect_depth":
            replay = ReplayConfig(depth=0, occupancy=replay.occupancy, coverage=replay.coverage)
        d = Section(d, section, ("lr", "batch", "weight_decay", "warmup_steps", "tolerance", "publish_every",
                                 "checkpoint_every", "augmentation", "initialisation", "wait_s", "initial_weights",
                                 "coverage_distant_steps", "fresh_on_resume",
                                 "max_refused_share", "hint_cache_mb", "device"))
        initial = d.optional(text, "initial_weights", what="a path to a weights file or null")
        lr = _per_network(d.get("lr", None), "learner.lr", {"depth": 1e-4, "occupancy": 1e-4, "coverage": 1e-4},
                          number, low=0, low_open=True)
        batch = _per_network(d.get("batch", None), "learner.batch", {"depth": 4, "occupancy": 1, "coverage": 1},
                             integer, minimum=1)
        return cls(replay=replay, lr=lr, batch=batch,
                   weight_decay=d.number("weight_decay", 0.01, 0),
                   warmup_steps=d.integer("warmup_steps", 200, 0),
                   tolerance=d.number("tolerance", 2.0, 0, low_open=True),
                   publish_every=d.integer("publish_every", 10, 1),
                   checkpoint_every=d.integer("checkpoint_every", 100, 1),
                   augmentation=AugmentationConfig.from_dict(d.get("augmentation", None)),
                   initialisation=InitialisationConfig.from_dict(d.get("initialisation", None)),
                   wait_s=d.number("wait_s", 0.05, 0, low_open=True), track=track,
                   initial_weights=initial, device=parse_device(d.get("device", "auto"), "learner.device"),
                   fresh_on_resume=d.boolean("fresh_on_resume", False),
                   max_refused_share=d.read(fraction, "max_refused_share", 0.1),
                   coverage_distant_steps=d.integer("coverage_distant_steps", 0, 0),
                   hint_cache_mb=d.integer("hint_cache_mb", 512, 0))

    @classmethod
    def from_cfg(cls, cfg: Mapping[str, Any]) -> "LearnerConfig":
        """From the composed config as a plain dict (its `learner`, `replay` and `track`)."""
        return cls.from_dict(cfg.get("learner"), cfg.get("replay"), cfg.get("track"))


@dataclass(frozen=True)
class BudgetConfig:
    """When a training run stops by itself: after `trajectories` per explorer or after
    `minutes`, whichever comes first; both None (`budget: null`): when stopped."""

    trajectories: int | None = None
    minutes: float | None = None

    @classmethod
    def from_dict(cls, d) -> "BudgetConfig":
        if d is None:
            return cls()
        d = Section(d, "budget", ("trajectories", "minutes"))
        trajectories = d.optional(integer, "trajectories", minimum=1)
        minutes = d.optional(number, "minutes", low=0, low_open=True)
        return cls(trajectories, minutes)

    @property
    def unbounded(self) -> bool:
        return self.trajectories is None and self.minutes is None

