"""Typed, validated configuration of the explorer room (`explorer:` and `margin:` sections).

Built once in the launch layer from plain dicts; nothing here reads Hydra. Every length
is a fraction of the scene box diagonal (the project's unit), so no setting
depends on a scene's units.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

from macarons_config.devices import parse_device
from macarons_config.errors import ConfigError
from macarons_config.readers import Section, fraction, positive
from macarons_contracts.tracks import TRACKS, parse_track
from workers.margins import MarginConfig

_SECTION = "explorer"


COVERAGE_PROXIES = ("frustums", "all")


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
        d = Section(d, _SECTION, [f for f in cls.__dataclass_fields__ if f not in ("margin", "track")])
        return cls(
            steps=d.integer("steps", 100, 1),
            frames_per_step=d.integer("frames_per_step", 4, 1),
            initial_frames=d.integer("initial_frames", 2, 1),
            proxies=d.integer("proxies", 100000, 1),
            carving_tolerance=d.read(fraction, "carving_tolerance", 0.05),
            carving_threshold=d.read(fraction, "carving_threshold", 0.95, allow_zero=False),
            history_tolerance=d.read(fraction, "history_tolerance", 0.05),
            point_fraction=d.read(fraction, "point_fraction", 0.05, allow_zero=False),
            epsilon=d.read(fraction, "epsilon", 0.01, allow_zero=False),
            cells=d.integer("cells", 100, 1),
            cell_capacity=d.integer("cell_capacity", 1000, 1),
            refill_points=d.integer("refill_points", 1000, 1),
            refill_every=d.integer("refill_every", 20, 1),
            sensor_range=d.read(positive, "sensor_range", 1.0),
            occupancy_queries=d.integer("occupancy_queries", 4096, 1),
            surface_capacity=d.integer("surface_capacity", 0, 0),
            seed=d.integer("seed", 0),
            coverage_proxies=d.choice("coverage_proxies", COVERAGE_PROXIES, "frustums"),
            margin=MarginConfig.from_dict(margin),
            track=parse_track(track),
            device=parse_device(d.get("device", "auto"), f"{_SECTION}.device"),
        )

    @classmethod
    def from_cfg(cls, cfg: Mapping[str, Any]) -> "ExplorerConfig":
        """From the composed config as a plain dict: its `explorer` and `margin` sections and the
        top-level `track`."""
        if cfg.get("explorer") is None:
            raise ConfigError(_SECTION, "section is missing (compose a preset)")
        return cls.from_dict(cfg.get("explorer"), cfg.get("margin"), cfg.get("track"))

    def as_dict(self) -> dict:
        return asdict(self)
