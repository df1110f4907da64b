"""Typed, validated configuration of the learner (`learner:` section, `replay:` group, `budget`).

Built once in launch.py from plain dicts; nothing here reads Hydra.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from macarons_config.devices import parse_device
from macarons_config.errors import ConfigError, reject_unknown, section_mapping
from models.config import NETWORK_NAMES

NETWORKS = NETWORK_NAMES


def _int(d: Mapping, key: str, section: str, default, minimum: int) -> int:
    value = d.get(key, default)
    full = f"{section}.{key}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or float(value) != int(value):
        raise ConfigError(full, f"must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(full, f"must be >= {minimum}, got {value}")
    return int(value)


def _float(d: Mapping, key: str, section: str, default, low: float = 0.0, high: float | None = None,
           open_low: bool = False) -> float:
    value = d.get(key, default)
    full = f"{section}.{key}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(full, f"must be a finite number, got {value!r}")
    if value < low or (open_low and value == low):
        raise ConfigError(full, f"must be {'>' if open_low else '>='} {low}, got {value}")
    if high is not None and value > high:
        raise ConfigError(full, f"must be <= {high}, got {value}")
    return float(value)


def _per_network(d, section: str, default: Mapping, parse) -> dict:
    d = section_mapping(d, section)
    reject_unknown(d, NETWORKS, section)
    return {name: parse(d, name, section, default[name]) for name in NETWORKS}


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
        d = section_mapping(d, "replay")
        reject_unknown(d, NETWORKS, "replay")
        return cls(**{n: _int(d, n, "replay", getattr(cls, n), 0) for n in NETWORKS})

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
        d = section_mapping(d, section)
        reject_unknown(d, ("brightness", "contrast", "saturation", "hue", "mirror_probability",
                      "rotation_probability"), section)
        return cls(brightness=_float(d, "brightness", section, 0.2, 0, 1),
                   contrast=_float(d, "contrast", section, 0.2, 0, 1),
                   saturation=_float(d, "saturation", section, 0.2, 0, 1),
                   hue=_float(d, "hue", section, 0.1, 0, 0.5),
                   mirror_probability=_float(d, "mirror_probability", section, 0.5, 0, 1),
                   rotation_probability=_float(d, "rotation_probability", section, 0.5, 0, 1))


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
        d = section_mapping(d, section)
        reject_unknown(d, ("iterations", "cubes", "surface_points", "proxies", "cameras", "lr"), section)
        return cls(iterations=_int(d, "iterations", section, 100, 0),
                   cubes=_int(d, "cubes", section, 4, 1),
                   surface_points=_int(d, "surface_points", section, 2000, 16),
                   proxies=_int(d, "proxies", section, 2000, 16),
                   cameras=_int(d, "cameras", section, 4, 2),
                   lr=_float(d, "lr", section, 1e-3, 0, open_low=True))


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
    device: str = "auto"

    @classmethod
    def from_dict(cls, d, replay=None, track=None) -> "LearnerConfig":
        from macarons_contracts.tracks import parse_track

        section = "learner"
        track = parse_track(track)
        replay = ReplayConfig.from_dict(replay)
        if track == "perfect_depth":
            replay = ReplayConfig(depth=0, occupancy=replay.occupancy, coverage=replay.coverage)
        d = section_mapping(d, section)
        reject_unknown(d, ("lr", "batch", "weight_decay", "warmup_steps", "tolerance", "publish_every",
                     "checkpoint_every", "augmentation", "initialisation", "wait_s", "initial_weights",
                     "coverage_distant_steps", "device"), section)
        initial = d.get("initial_weights")
        if initial is not None and (not isinstance(initial, str) or not initial.strip()):
            raise ConfigError("learner.initial_weights", f"must be a path to a weights file or null, got {initial!r}")
        lr = _per_network(d.get("lr"), "learner.lr", {"depth": 1e-4, "occupancy": 1e-4, "coverage": 1e-4},
                          lambda m, k, s, v: _float(m, k, s, v, 0, open_low=True))
        batch = _per_network(d.get("batch"), "learner.batch", {"depth": 4, "occupancy": 1, "coverage": 1},
                             lambda m, k, s, v: _int(m, k, s, v, 1))
        return cls(replay=replay, lr=lr, batch=batch,
                   weight_decay=_float(d, "weight_decay", section, 0.01),
                   warmup_steps=_int(d, "warmup_steps", section, 200, 0),
                   tolerance=_float(d, "tolerance", section, 2.0, 0, open_low=True),
                   publish_every=_int(d, "publish_every", section, 10, 1),
                   checkpoint_every=_int(d, "checkpoint_every", section, 100, 1),
                   augmentation=AugmentationConfig.from_dict(d.get("augmentation")),
                   initialisation=InitialisationConfig.from_dict(d.get("initialisation")),
                   wait_s=_float(d, "wait_s", section, 0.05, 0, open_low=True), track=track,
                   initial_weights=initial, device=parse_device(d.get("device", "auto"), "learner.device"),
                   coverage_distant_steps=_int(d, "coverage_distant_steps", section, 0, 0))

    @classmethod
    def from_cfg(cls, cfg: Any) -> "LearnerConfig":
        """From the composed config (dict or DictConfig with `learner`, `replay`, `track`)."""
        return cls.from_dict(_plain(cfg.get("learner")), _plain(cfg.get("replay")), cfg.get("track"))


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
        d = section_mapping(d, "budget")
        reject_unknown(d, ("trajectories", "minutes"), "budget")
        trajectories = None if d.get("trajectories") is None else _int(d, "trajectories", "budget", 1, 1)
        minutes = None if d.get("minutes") is None else _float(d, "minutes", "budget", 1, 0, open_low=True)
        return cls(trajectories, minutes)

    @property
    def unbounded(self) -> bool:
        return self.trajectories is None and self.minutes is None


def _plain(node):
    if node is None or isinstance(node, (dict, list, int, float, str)):
        return node
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
