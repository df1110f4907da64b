"""Typed, validated configuration of the explorer room (`explorer:` and `margin:` sections).

Built once in launch.py from plain dicts; nothing here reads Hydra. Every length
is a fraction of the scene box diagonal (the project's unit), so no setting
depends on a scene's units.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

from macarons_config.devices import parse_device
from macarons_config.errors import ConfigError
from macarons_contracts.tracks import TRACKS, parse_track
from workers.margins import MarginConfig

_SECTION = "explorer"


def _get(d: Mapping, key: str, default):
    return d[key] if key in d else default


def _int(d: Mapping, key: str, default: int, minimum: int) -> int:
    value = _get(d, key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or float(value) != int(value):
        raise ConfigError(f"{_SECTION}.{key}", f"must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{_SECTION}.{key}", f"must be >= {minimum}, got {value}")
    return int(value)


def _fraction(d: Mapping, key: str, default: float, low_open: bool = True, high: float | None = 1.0,
              allow_zero: bool = False) -> float:
    value = _get(d, key, default)
    full = f"{_SECTION}.{key}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(full, f"must be a finite number, got {value!r}")
    value = float(value)
    if value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(full, f"must be {'>= 0' if allow_zero else '> 0'}, got {value}")
    if high is not None and value > high:
        raise ConfigError(full, f"must be <= {high}, got {value}")
    return value


COVERAGE_PROXIES = ("frustums", "all")


def _coverage_proxies(value: Any) -> str:
    if value not in COVERAGE_PROXIES:
        raise ConfigError(f"{_SECTION}.coverage_proxies", f"must be one of {list(COVERAGE_PROXIES)}, got {value!r}")
    return str(value)


@dataclass(frozen=True)
class ExplorerConfig:
    """One explorer's trajectory loop.

    steps: NBV steps per trajectory (paper 100).
    frames_per_step: n >= 1 frames captured flying to the next pose, the last being
      the pose frame (paper 4).
    initial_frames: frames flown into the start pose before frame 0; they are the
      depth network's sources for the start frame (>= 1; REFERENCE m = 2).
    proxies: proxy points sampled uniformly in the scene box at trajectory start.
    carving_tolerance: how far in front of a depth surface a point still counts as
      behind it (fraction of the box diagonal; paper ~5 % of the box).
    carving_threshold: occupied iff n_behind / n_in_view >= this, in (0, 1] (paper 0.95).
    history_tolerance: how far behind the depth surface a point may sit and still be
      recorded in its camera history (fraction of the box diagonal).
    point_fraction: fraction of a depth map's pixels back-projected into S_t (paper 5 %).
    epsilon: a surface point is new when farther than this from S_t (fraction of the
      box diagonal); also the size of the cells coverage targets are counted on.
    cells: about this many cells of the scene box for the filtered surface S'_t (paper 50-150).
    cell_capacity: at most this many points of S'_t per cell (paper 1,000).
    refill_points: points of S_t offered to the cells per step, progressively (paper 1,000).
    refill_every: every this many steps, every pending point of S_t is offered (paper 20).
    sensor_range: depths beyond this say nothing (fraction of the box diagonal).
    occupancy_queries: at most this many supervised proxies stored per step.
    surface_capacity: rows of S_t a trajectory may store; 0: frames x pixels x fraction.
    seed: base seed of the explorer's draws (proxies, back-projection, coverage sampling).
    coverage_proxies: which proxies a step stores for the coverage replay (with their occupancy
      and history at the step's start): "frustums", those its own cameras may draw (the least
      that replays the step exactly); "all", every proxy above the occupancy threshold, so that
      replay may also score distant cameras of the trajectory (learner.coverage_distant_steps).
    margin: the carving margin schedule (`margin:` section).
    track: the training track (top-level `track` key, see TRACKS); `depth` is the depth
      source it implies for workers.explorer.Explorer.
    device: where the explorer's networks, tensors and generators live: "auto" (CUDA when torch
      sees a GPU in the explorer's process), "cpu", "cuda" or "cuda:N" (models.device); the
      evaluation's learned planners follow it too.
    """

    steps: int = 100
    frames_per_step: int = 4
    initial_frames: int = 2
    proxies: int = 100000
    carving_tolerance: float = 0.05
    carving_threshold: float = 0.95
    history_tolerance: float = 0.05
    point_fraction: float = 0.05
    epsilon: float = 0.01
    cells: int = 100
    cell_capacity: int = 1000
    refill_points: int = 1000
    refill_every: int = 20
    sensor_range: float = 1.0
    occupancy_queries: int = 4096
    surface_capacity: int = 0
    seed: int = 0
    coverage_proxies: str = "frustums"
    margin: MarginConfig = field(default_factory=MarginConfig)
    track: str = "rgb"
    device: str = "auto"

    @property
    def depth(self) -> str:
        """The explorer's depth source: "network" (RGB only) or "ground_truth" (perfect depth)."""
        return TRACKS[self.track]

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, margin: Mapping[str, Any] | None = None,
                  track: Any = "rgb") -> "ExplorerConfig":
        d = dict(d or {})
        known = {f for f in cls.__dataclass_fields__ if f not in ("margin", "track")}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"{_SECTION}.{unknown[0]}", f"unknown key (known: {sorted(known)})")
        if margin is not None and not isinstance(margin, Mapping):
            raise ConfigError("margin", f"must be a mapping, got {type(margin).__name__}")
        seed = _get(d, "seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ConfigError(f"{_SECTION}.seed", f"must be an integer, got {seed!r}")
        return cls(
            steps=_int(d, "steps", 100, 1),
            frames_per_step=_int(d, "frames_per_step", 4, 1),
            initial_frames=_int(d, "initial_frames", 2, 1),
            proxies=_int(d, "proxies", 100000, 1),
            carving_tolerance=_fraction(d, "carving_tolerance", 0.05, allow_zero=True),
            carving_threshold=_fraction(d, "carving_threshold", 0.95),
            history_tolerance=_fraction(d, "history_tolerance", 0.05, allow_zero=True),
            point_fraction=_fraction(d, "point_fraction", 0.05),
            epsilon=_fraction(d, "epsilon", 0.01),
            cells=_int(d, "cells", 100, 1),
            cell_capacity=_int(d, "cell_capacity", 1000, 1),
            refill_points=_int(d, "refill_points", 1000, 1),
            refill_every=_int(d, "refill_every", 20, 1),
            sensor_range=_fraction(d, "sensor_range", 1.0, high=None),
            occupancy_queries=_int(d, "occupancy_queries", 4096, 1),
            surface_capacity=_int(d, "surface_capacity", 0, 0),
            seed=seed,
            coverage_proxies=_coverage_proxies(d.get("coverage_proxies", "frustums")),
            margin=MarginConfig.from_dict(dict(margin or {})),
            track=parse_track(track),
            device=parse_device(_get(d, "device", "auto"), f"{_SECTION}.device"),
        )

    @classmethod
    def from_cfg(cls, cfg: Any) -> "ExplorerConfig":
        """From a composed config (plain dict or OmegaConf): its `explorer` and `margin` sections
        and the top-level `track`."""
        def plain(node):
            if node is None or isinstance(node, dict):
                return node
            try:
                from omegaconf import OmegaConf
                if OmegaConf.is_config(node):
                    return OmegaConf.to_container(node, resolve=True)
            except ImportError:
                pass
            return dict(node)

        if cfg.get("explorer") is None:
            raise ConfigError(_SECTION, "section is missing (compose a preset)")
        return cls.from_dict(plain(cfg.get("explorer")), plain(cfg.get("margin")), cfg.get("track"))

    def as_dict(self) -> dict:
        return asdict(self)
