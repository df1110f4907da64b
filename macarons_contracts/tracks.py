"""The training tracks (top-level `track` key) and the depth each track's explorers perceive
with, read by the explorers, the learner, the evaluation and the launch layer alike.

`rgb` is MACARONS itself; `perfect_depth` is the paper's MACARONS-NBV ablation (the renderer's
depth, so occupancy and coverage learn apart from the depth network), never the default and
named in every output of a run.
"""

from __future__ import annotations

from typing import Any

from macarons_config.readers import choice

TRACKS = {"rgb": "network", "perfect_depth": "ground_truth"}


def parse_track(value: Any) -> str:
    """The top-level `track` key: one of TRACKS (absent: "rgb")."""
    return choice("rgb" if value is None else value, "track", TRACKS)
