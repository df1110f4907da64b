"""Typed, validated sizes of the three networks (built once from a plain dict).

All lengths (``d_min``, ``d_max``, ``tau``) are in NORMALISED units: the
caller divides positions by a scene scale (the box diagonal), so nothing here
depends on a scene's units. Image size is not part of these configs: every
network is resolution-agnostic (the image comes from the ``camera:`` section).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields, is_dataclass
from typing import Any, Mapping

from macarons_config.errors import ConfigError
from macarons_config.readers import Section, boolean, integer, integers, number, positive

# The three networks, in the order every weights file, checkpoint and update count lists them.
NETWORK_NAMES = ("depth", "occupancy", "coverage")


def _read_field(default, value, key: str):
    """A field's value read by the type of its default (bool, int, float, tuple of ints); a
    string is left to the config's validate."""
    if isinstance(default, bool):
        return boolean(value, key)
    if isinstance(default, int):
        return integer(value, key)
    if isinstance(default, float):
        return number(value, key)
    if isinstance(default, tuple):
        return integers(value, key)
    return value


def _build(cls, d: Mapping[str, Any] | None, prefix: str):
    """Instantiate a config dataclass from a dict, rejecting unknown keys."""
    d = Section(d, prefix, [f.name for f in fields(cls)])
    values = {f.name: _read_field(f.default, d.get(f.name), d.key(f.name)) for f in fields(cls) if f.name in d}
    obj = cls(**values)
    obj.validate(prefix)
    return obj


def _positive(prefix: str, name: str, value) -> None:
    positive(value, f"{prefix}.{name}")


@dataclass(frozen=True)
class DepthNetConfig:
    """Depth network (cost volume + ResNet18-style U-Net) and its loss."""

    encoder_width: int = 64          # channels of the stem / layer1 (ResNet18: 64)
    decoder_channels: tuple = (16, 32, 64, 128, 256)
    num_planes: int = 96             # depth planes of the cost volume
    d_min: float = 0.001             # nearest plane / smallest depth (normalised units)
    d_max: float = 1.5               # farthest plane / largest depth (normalised units)
    num_sources: int = 2             # m previous frames in the cost volume
    ssim_weight: float = 0.85        # photometric: w * (1 - SSIM)/2 + (1 - w) * L1
    smoothness_weight: float = 0.001  # halved per scale
    point_fraction: float = 0.05     # fraction of filtered pixels back-projected
    plane_spacing: str = "linear"    # cost-volume planes even in depth (paper), "inverse" or "log"
    output_spacing: str = "inverse"  # network output -> depth: linear in 1/depth (Monodepth2), "log", "linear"
    soft_argmin: bool = False        # decoder refines the cost volume's soft-argmin (MVS networks)
    soft_argmin_sharpness: float = 20.0  # initial softmax sharpness over the (weighted) cost
    photometric_cost: bool = False   # an RGB plane-sweep cost beside the feature cost (MonoRec)
    automask: bool = False           # loss ignores pixels no warp explains better than none (Monodepth2)
    hint_planes: int = 0             # planes of the Depth Hints sweep in the loss (log-spaced); 0: no hints
    hint_window: int = 1             # the sweep picks each pixel's plane by its error averaged over w x w pixels

    def validate(self, prefix: str = "models.depth"):
        for name in ("encoder_width", "num_planes", "num_sources", "d_min", "d_max"):
            _positive(prefix, name, getattr(self, name))
        if self.d_max <= self.d_min:
            raise ConfigError(f"{prefix}.d_max", f"must exceed d_min={self.d_min}, got {self.d_max}")
        if len(self.decoder_channels) != 5 or min(self.decoder_channels) <= 0:
            raise ConfigError(f"{prefix}.decoder_channels",
                              f"must be 5 positive integers, got {self.decoder_channels!r}")
        if not 0.0 <= self.ssim_weight <= 1.0:
            raise ConfigError(f"{prefix}.ssim_weight", f"must be in [0, 1], got {self.ssim_weight}")
        if self.smoothness_weight < 0:
            raise ConfigError(f"{prefix}.smoothness_weight", "must be >= 0")
        for name in ("plane_spacing", "output_spacing"):
            if getattr(self, name) not in ("linear", "inverse", "log"):
                raise ConfigError(f"{prefix}.{name}",
                                  f"must be 'linear', 'inverse' or 'log', got {getattr(self, name)!r}")
        if self.soft_argmin and self.output_spacing != self.plane_spacing:
            # The output refines the soft-argmin position along the planes: one axis for both.
            raise ConfigError(f"{prefix}.output_spacing",
                              f"must equal plane_spacing ({self.plane_spacing!r}) when soft_argmin is on, "
                              f"got {self.output_spacing!r}")
        _positive(prefix, "soft_argmin_sharpness", self.soft_argmin_sharpness)
        if self.hint_planes < 0 or self.hint_planes == 1:
            raise ConfigError(f"{prefix}.hint_planes", f"must be 0 (no hints) or >= 2, got {self.hint_planes}")
        if self.hint_window < 1 or self.hint_window % 2 == 0:
            raise ConfigError(f"{prefix}.hint_window", f"must be an odd number >= 1, got {self.hint_window}")
        if not 0.0 < self.point_fraction <= 1.0:
            raise ConfigError(f"{prefix}.point_fraction",
                              f"must be in (0, 1], got {self.point_fraction}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, prefix: str = "models.depth"):
        return _build(cls, d, prefix)


@dataclass(frozen=True)
class HistoryConfig:
    """Camera-history histogram bins and the spherical-harmonic degree."""

    elevation_bins: int = 7
    azimuth_bins: int = 14
    sh_degrees: int = 8              # degrees 0 .. sh_degrees-1 -> sh_degrees**2 coefficients

    @property
    def num_bins(self) -> int:
        return self.elevation_bins * self.azimuth_bins

    @property
    def num_coefficients(self) -> int:
        return self.sh_degrees ** 2

    def validate(self, prefix: str = "models.history"):
        for name in ("elevation_bins", "azimuth_bins", "sh_degrees"):
            _positive(prefix, name, getattr(self, name))
        if self.sh_degrees > 12:
            raise ConfigError(f"{prefix}.sh_degrees", f"must be <= 12, got {self.sh_degrees}")

    @classmethod
    def from_dict(cls, d, prefix: str = "models.history"):
        return _build(cls, d, prefix)


@dataclass(frozen=True)
class OccupancyNetConfig:
    """Volume occupancy network: kNN self-attention at several scales."""

    k: int = 16                      # neighbours per scale
    num_scales: int = 3
    downsample: int = 4              # each coarser scale keeps 1/downsample of the points
    surface_points: int = 100000     # cap of the finest scale (order-free random subset)
    local_width: int = 128
    local_heads: int = 4
    local_layers: int = 2            # self-attention layers per scale
    global_points: int = 2048        # random surface points for the global feature
    global_width: int = 128
    point_width: int = 64            # embedding of the query point
    history_width: int = 64          # embedding of the camera-history feature
    head_width: int = 256
    head_layers: int = 3
    sh_degrees: int = 8              # must match models.history.sh_degrees
    knn_chunk: int = 4096            # queries per chunk (kNN and local features; memory bound)
    knn: str = "cdist"               # neighbour search on CPU: "cdist" (+ topk, per chunk) or "tree" (scipy)

    @property
    def history_features(self) -> int:
        return self.sh_degrees ** 2

    def validate(self, prefix: str = "models.occupancy"):
        for f in fields(self):
            if f.name != "knn":
                _positive(prefix, f.name, getattr(self, f.name))
        if self.knn not in ("cdist", "tree"):
            raise ConfigError(f"{prefix}.knn", f"must be 'cdist' or 'tree', got {self.knn!r}")
        if self.downsample < 2 and self.num_scales > 1:
            raise ConfigError(f"{prefix}.downsample", "must be >= 2 with several scales")
        if self.local_width % self.local_heads:
            raise ConfigError(f"{prefix}.local_width",
                              f"must be divisible by local_heads={self.local_heads}")
        if self.global_width % self.local_heads:
            raise ConfigError(f"{prefix}.global_width",
                              f"must be divisible by local_heads={self.local_heads}")

    @classmethod
    def from_dict(cls, d, prefix: str = "models.occupancy"):
        return _build(cls, d, prefix)


@dataclass(frozen=True)
class CoverageNetConfig:
    """Surface coverage gain network and the coverage-gain estimate."""

    width: int = 256
    heads: int = 4
    layers: int = 3
    ffn_width: int = 320
    sh_degrees: int = 8              # must match models.history.sh_degrees
    num_samples: int = 2048          # N points drawn per candidate camera
    occupancy_threshold: float = 0.1  # proxies below this do not count in V_c nor get drawn
    tau: float = 0.2                 # l(c;p) = 1 if d <= tau else (tau/d)^2 (normalised units)

    @property
    def num_coefficients(self) -> int:
        return self.sh_degrees ** 2

    def validate(self, prefix: str = "models.coverage"):
        for name in ("width", "heads", "layers", "ffn_width", "sh_degrees", "num_samples", "tau"):
            _positive(prefix, name, getattr(self, name))
        if self.width % self.heads:
            raise ConfigError(f"{prefix}.width", f"must be divisible by heads={self.heads}")
        if not 0.0 <= self.occupancy_threshold < 1.0:
            raise ConfigError(f"{prefix}.occupancy_threshold",
                              f"must be in [0, 1), got {self.occupancy_threshold}")

    @classmethod
    def from_dict(cls, d, prefix: str = "models.coverage"):
        return _build(cls, d, prefix)


@dataclass(frozen=True)
class ModelsConfig:
    """The whole ``models:`` section of a preset."""

    depth: DepthNetConfig
    occupancy: OccupancyNetConfig
    coverage: CoverageNetConfig
    history: HistoryConfig

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, prefix: str = "models"):
        parts = {"depth": DepthNetConfig, "occupancy": OccupancyNetConfig,
                 "coverage": CoverageNetConfig, "history": HistoryConfig}
        d = Section(d, prefix, parts)
        built = {name: part.from_dict(d.section(name).values, d.key(name)) for name, part in parts.items()}
        history = built["history"]
        for name in ("occupancy", "coverage"):
            if built[name].sh_degrees != history.sh_degrees:
                raise ConfigError(
                    f"{prefix}.{name}.sh_degrees",
                    f"must equal {prefix}.history.sh_degrees={history.sh_degrees}, "
                    f"got {built[name].sh_degrees}")
        return cls(**built)

    @classmethod
    def from_cfg(cls, cfg: Mapping[str, Any]) -> "ModelsConfig":
        """From the composed config as a plain dict (reads only ``models``)."""
        return cls.from_dict(cfg.get("models"))


def config_defaults(config) -> dict:
    """The default value of every field of a (nested) config dataclass that has one, nested as
    dataclasses.asdict nests the config (models.weights_file.config_differences)."""
    out = {}
    for field in fields(config):
        value = getattr(config, field.name)
        if is_dataclass(value):
            out[field.name] = config_defaults(value)
        elif field.default is not MISSING:
            out[field.name] = field.default
        elif field.default_factory is not MISSING:
            out[field.name] = field.default_factory()
    return out


# Keys that only the training loss reads: a weights file fits whatever they are (a fine-tune may
# change its loss); every other key shapes what the networks compute or how it is read.
LOSS_ONLY_KEYS = {"depth": ("ssim_weight", "smoothness_weight", "automask", "hint_planes", "hint_window")}


def without_loss_only_keys(models: Mapping[str, Any] | None) -> Mapping[str, Any] | None:
    """A models config dict (asdict or a weights file's metadata) without LOSS_ONLY_KEYS."""
    if not isinstance(models, Mapping):
        return models
    return {section: ({k: v for k, v in values.items() if k not in LOSS_ONLY_KEYS.get(section, ())}
                      if isinstance(values, Mapping) else values) for section, values in models.items()}
