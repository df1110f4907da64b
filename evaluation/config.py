"""Typed, validated configuration of the evaluation room.

Built once in the launch layer from the composed config as a plain dict (``evaluation:``
section plus the top-level ``policy`` key and ``seed``) and handed to the
room; nothing here reads Hydra. Every length is a fraction of the
scene box diagonal, so no setting depends on a scene's units.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any, Mapping

from macarons_config.errors import ConfigError
from macarons_config.readers import Section, integer, text
from macarons_contracts.planners import LearnedPlanners
from evaluation.learned_weights import TRAINED_POLICIES, WeightsChoice, check_rgb_policy, choose_weights

VARIANTS = ("visibility", "backprojection")
POLICIES = ("random", "volumetric", "oracle", "macarons", "macarons_perfect_depth",
            "macarons_untrained", "macarons_perfect_depth_untrained")
# The learned planners (built by workers/planner.py): they need the explorer / models sections,
# gathered into EvaluationConfig.planner by from_cfg with the reader the launch layer hands it;
# the trained ones also a weights file (evaluation/learned_weights.py), the untrained controls
# fresh seeded networks.
LEARNED_POLICIES = ("macarons", "macarons_perfect_depth", "macarons_untrained",
                    "macarons_perfect_depth_untrained")
# The keys of the `evaluation:` section.
_KEYS = ("variant", "n_points", "sensor_range", "depth_tolerance", "cover_distance", "pixel_slack", "voxel_cells",
         "ray_stride", "steps", "n_starts", "frames_per_step", "progress", "write_trajectories", "weights",
         "diagnostics_every", "shipped_weights", "allow_perfect_depth_stages", "reconstruction_tau",
         "reconstruction_points", "export")


def parse_policies(value: Any) -> tuple[str, ...]:
    """The top-level ``policy`` key: one name, a comma-separated string, or a list."""
    if isinstance(value, str):
        names = [name.strip() for name in value.split(",") if name.strip()]
    elif isinstance(value, (list, tuple)) or (
        hasattr(value, "__iter__") and not isinstance(value, Mapping)
    ):
        names = [str(name).strip() for name in value]
    else:
        raise ConfigError("policy", f"must be a name or a list of names, got {value!r}")
    if not names:
        raise ConfigError("policy", "names no policy")
    for name in names:
        if name not in POLICIES:
            raise ConfigError("policy", f"unknown policy {name!r}; choose from {list(POLICIES)}")
    if len(set(names)) != len(names):
        raise ConfigError("policy", f"lists a policy twice: {names}")
    return tuple(names)


@dataclass(frozen=True)
class CoverageConfig:
    """How ground-truth coverage is measured.

    variant: "visibility" (frustum + range + depth test against the pose
      frame's ground-truth depth) or "backprojection" (the authors' protocol:
      covered when a back-projected ground-truth depth point lies within
      ``cover_distance``).
    n_points: ground-truth surface points per scene (paper 100,000).
    sensor_range: maximal z-depth a camera senses, fraction of the box diagonal.
    depth_tolerance: how far behind the depth surface a point may sit and
      still count as visible, fraction of the box diagonal; ``pixel_slack``
      times the depth map's local slope per pixel is added, for slanted faces.
    cover_distance: the authors' variant's radius, fraction of the box diagonal.
    """

    variant: str
    n_points: int
    sensor_range: float
    depth_tolerance: float
    cover_distance: float
    pixel_slack: float = 1.0


@dataclass(frozen=True)
class VolumetricConfig:
    """The volumetric information-gain baseline.

    cells: voxels along the longest side of the scene box.
    ray_stride: one ray every ``ray_stride`` pixels in each image direction,
      both for integrating depth and for scoring candidates.
    """

    cells: int
    ray_stride: int


@dataclass(frozen=True)
class DiagnosticsConfig:
    """Learning diagnostics of the learned planners from ground truth (logged, never trained
    on; evaluation/learning_diagnostics.py).

    every: the occupancy (AUROC, accuracy of the proxies against Scene.inside) and coverage
      gain (Spearman of predicted against true gains over a decision's candidates)
      diagnostics run at the decisions of steps 0, every, 2 every, ... and the last step;
      depth is measured on every frame. The true gains render every candidate, so this is
      the cost knob.
    coverage: how the true gains are measured (the evaluation's coverage protocol).
    reconstruction_tau, reconstruction_points: the map's quality at the same decisions
      (evaluation/map_tracker.py; EvaluationConfig's keys of the same names).
    """

    every: int
    coverage: CoverageConfig
    reconstruction_tau: float = 0.005
    reconstruction_points: int = 5000


@dataclass(frozen=True)
class EvaluationConfig:
    """One evaluation run.

    steps: NBV steps per trajectory (the curve has steps + 1 values).
    n_starts: seeded start poses per scene (taken from scene.start_poses).
    frames_per_step: frames captured flying to the next pose, the last being
      the pose frame itself (paper n = 4).
    policies: names from POLICIES, in report order.
    seed: base seed of point sampling and of the random policies.
    progress: draw a progress bar.
    write_trajectories: one JSON file per (scene, policy, start).
    weights: weights file or learner checkpoint of the trained learned planners, or None
      (then shipped_weights, the file that ships with the repository, is used).
    shipped_weights: repository-relative path of the shipped weights, or None.
    weights_used: evaluation.learned_weights.WeightsChoice, the checked file the trained
      learned planners fly with (set by from_cfg when one is asked for), else None.
    diagnostics_every: cadence of the learning diagnostics of the learned planners (and of
      training trajectories), see DiagnosticsConfig; 0: none.
    allow_perfect_depth_stages: let `macarons` (the RGB-only policy) fly a weights file with a
      perfect_depth training stage (refused otherwise: evaluation/learned_weights.py).
    planner: the learned planners' settings (macarons_contracts.planners.LearnedPlanners) when a
      learned policy is asked for, else None.
    reconstruction_tau: the threshold of the map's precision, recall and F-score, a fraction of the
      box diagonal (1 % and 2 % are reported beside it); reconstruction_points: the most points of
      a trajectory's S_t measured against the true surface (evaluation/map_tracker.py).
    export: each learned trajectory's map and flight beside its file (PLY, GLB, PNG, GIF:
      evaluation/exports.py).
    """

    coverage: CoverageConfig
    volumetric: VolumetricConfig
    steps: int
    n_starts: int
    frames_per_step: int
    policies: tuple[str, ...]
    seed: int = 0
    progress: bool = True
    write_trajectories: bool = True
    weights: str | None = None
    diagnostics_every: int = 10
    planner: LearnedPlanners | None = None
    shipped_weights: str | None = None
    weights_used: WeightsChoice | None = None
    allow_perfect_depth_stages: bool = False
    reconstruction_tau: float = 0.005
    reconstruction_points: int = 5000
    export: bool = True

    @staticmethod
    def from_dict(d: Mapping[str, Any], policy: Any = None, seed: int = 0) -> "EvaluationConfig":
        """Build from the ``evaluation`` section; ``policy`` is the top-level key."""
        if not isinstance(d, Mapping):
            raise ConfigError("evaluation", f"must be a mapping, got {type(d).__name__}")
        d = Section(d, "evaluation", _KEYS)
        coverage = CoverageConfig(
            variant=d.choice("variant", VARIANTS, "visibility"),
            n_points=d.integer("n_points", minimum=1),
            sensor_range=d.number("sensor_range", low=0.0, low_open=True),
            depth_tolerance=d.number("depth_tolerance", low=0.0),
            cover_distance=d.number("cover_distance", low=0.0, low_open=True),
            pixel_slack=d.number("pixel_slack", 1.0, low=0.0),
        )
        volumetric = VolumetricConfig(cells=d.integer("voxel_cells", minimum=2, maximum=512),
                                      ray_stride=d.integer("ray_stride", minimum=1))
        if policy is None:
            raise ConfigError("policy", "is missing (a name or a list of names)")
        progress, write_trajectories = d.boolean("progress", True), d.boolean("write_trajectories", True)
        weights = d.optional(text, "weights", what="a checkpoint path or null")
        shipped = d.optional(text, "shipped_weights", what="a path or null")
        return EvaluationConfig(
            coverage=coverage,
            volumetric=volumetric,
            steps=d.integer("steps", minimum=1),
            n_starts=d.integer("n_starts", minimum=1),
            frames_per_step=d.integer("frames_per_step", minimum=1),
            policies=parse_policies(policy),
            seed=integer(seed, "seed"),
            progress=progress,
            write_trajectories=write_trajectories,
            weights=weights,
            shipped_weights=shipped,
            diagnostics_every=d.integer("diagnostics_every", 10, minimum=0),
            allow_perfect_depth_stages=d.boolean("allow_perfect_depth_stages", False),
            reconstruction_tau=d.number("reconstruction_tau", 0.005, low=0.0, high=1.0, low_open=True),
            reconstruction_points=d.integer("reconstruction_points", 5000, minimum=1),
            export=d.boolean("export", True),
        )

    @staticmethod
    def from_cfg(cfg: Mapping[str, Any], planners=None) -> "EvaluationConfig":
        """From the composed config as a plain dict: its ``evaluation`` section, the top-level
        ``policy`` and ``seed`` keys. planners: the reader of the learned
        planners' settings, (cfg, weights, seed) -> macarons_contracts.planners.LearnedPlanners
        (the launch layer passes workers.planner.PlannerSettings.from_cfg); needed only when a
        learned policy is asked for."""
        if "evaluation" not in cfg or cfg["evaluation"] is None:
            raise ConfigError("evaluation", "section is missing (compose a preset)")
        config = EvaluationConfig.from_dict(cfg["evaluation"], policy=cfg.get("policy"), seed=cfg.get("seed", 0))
        from macarons_contracts.tracks import parse_track

        if parse_track(cfg.get("track", "rgb")) != "rgb":
            raise ConfigError("track", "is a training setting; task=evaluate flies the perfect-depth planner "
                                       "as a policy: policy=[macarons_perfect_depth,...]")
        learned = [name for name in config.policies if name in LEARNED_POLICIES]
        if learned:
            if planners is None:
                raise ValueError(f"{learned} are learned planners: EvaluationConfig.from_cfg needs `planners`, the "
                                 f"reader of their settings (workers.planner.PlannerSettings.from_cfg)")
            planner = planners(cfg, None, config.seed)
            if set(config.policies) & set(TRAINED_POLICIES):
                # Checked here, before any scene is built: a missing or misfit file stops the run.
                used = choose_weights(config.weights, config.shipped_weights, planner.models, planner.preset)
                if "macarons" in config.policies:
                    check_rgb_policy(used, config.allow_perfect_depth_stages)
                planner = planner.with_weights(used.path)
                config = replace(config, weights_used=used)
            config = replace(config, planner=planner)
        return config

    @property
    def diagnostics(self) -> DiagnosticsConfig | None:
        """The learning diagnostics' settings, None when they are off."""
        if self.diagnostics_every == 0:
            return None
        return DiagnosticsConfig(every=self.diagnostics_every, coverage=self.coverage,
                                 reconstruction_tau=self.reconstruction_tau,
                                 reconstruction_points=self.reconstruction_points)

    def as_dict(self) -> dict:
        """JSON-ready copy, recorded in every output."""
        out = {}
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name == "planner":
                value = None if value is None else value.as_dict()
            elif hasattr(value, "__dataclass_fields__"):
                value = {f.name: getattr(value, f.name) for f in fields(value)}
            elif isinstance(value, tuple):
                value = list(value)
            out[field.name] = value
        return out
