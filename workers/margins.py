"""Carving margin schedules: how far from new surface occupancy is supervised.

Space carving is only trustworthy near surface that depth maps have seen, so the
explorer supervises proxy points within a margin of the newly reconstructed
surface, and lets that margin grow as the trajectory covers more of the scene
(paper, appendix "Pseudo-GT volume occupancy"). Margins are fractions of the
scene box's longest side, so nothing depends on the scene's units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from macarons_config.errors import ConfigError
from macarons_config.readers import Section

SCHEDULES = ("arctan", "linear", "constant")


@dataclass(frozen=True)
class MarginConfig:
    """schedule: one of SCHEDULES.
    start_fraction, end_fraction: margin at the first and last step, as fractions of
    the box's longest side (the paper grows from ~0 to about half the box).
    sharpness: slope of the arctan schedule around mid-trajectory (paper: 10).
    """

    schedule: str = "arctan"
    start_fraction: float = 0.0
    end_fraction: float = 0.5
    sharpness: float = 10.0

    def __post_init__(self):
        if self.schedule not in SCHEDULES:
            raise ConfigError("margin.schedule", f"must be one of {SCHEDULES}, got {self.schedule!r}")
        for key in ("start_fraction", "end_fraction"):
            value = getattr(self, key)
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"margin.{key}", f"must be a finite number >= 0, got {value}")
        if self.end_fraction < self.start_fraction:
            raise ConfigError("margin.end_fraction",
                              f"must be >= margin.start_fraction ({self.start_fraction}), got {self.end_fraction}")
        if not (math.isfinite(self.sharpness) and self.sharpness > 0):
            raise ConfigError("margin.sharpness", f"must be > 0, got {self.sharpness}")

    @classmethod
    def from_dict(cls, values) -> "MarginConfig":
        """From the `margin:` section (None: the defaults); each key typed by the shared readers,
        the relations between them checked by __post_init__."""
        d = Section(values, "margin", ("schedule", "start_fraction", "end_fraction", "sharpness"))
        return cls(schedule=d.choice("schedule", SCHEDULES, cls.schedule),
                   start_fraction=d.number("start_fraction", cls.start_fraction, 0),
                   end_fraction=d.number("end_fraction", cls.end_fraction, 0),
                   sharpness=d.number("sharpness", cls.sharpness, 0, low_open=True))


def schedule_fraction(config: MarginConfig, step: int, n_steps: int) -> float:
    """Progress of the schedule in [0, 1] at `step` of a trajectory of `n_steps`."""
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    if not 0 <= step < n_steps:
        raise ValueError(f"step must lie in [0, {n_steps}), got {step}")
    u = step / (n_steps - 1) if n_steps > 1 else 1.0
    if config.schedule == "constant":
        return 1.0
    if config.schedule == "linear":
        return u
    half_span = math.atan(config.sharpness * 0.5)
    return (math.atan(config.sharpness * (u - 0.5)) + half_span) / (2.0 * half_span)


def carving_margin(config: MarginConfig, step: int, n_steps: int, box_longest_side: float) -> float:
    """The margin (scene units) at `step`: start + fraction * (end - start), scaled by the box.

    `constant` uses end_fraction throughout.
    """
    if not (math.isfinite(box_longest_side) and box_longest_side > 0):
        raise ValueError(f"box_longest_side must be > 0, got {box_longest_side}")
    progress = schedule_fraction(config, step, n_steps)
    fraction = config.start_fraction + progress * (config.end_fraction - config.start_fraction)
    return fraction * box_longest_side
