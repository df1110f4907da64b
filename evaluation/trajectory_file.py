"""The trajectory file task=evaluate writes, one per (scene, policy, start): its format tag and its
one reader (the file's fields: docs/evaluation.md). It imports nothing of the evaluation, so the
independent coverage check (evaluation/recompute.py) reads files the way the reports write them
without sharing their code."""

from __future__ import annotations

import json
from pathlib import Path

TRAJECTORY_FORMAT = "macarons-trajectory/1"


class TrajectoryFileError(ValueError):
    """A trajectory file cannot be read; the message names the file and what is wrong."""


def read_trajectory(path) -> dict:
    """The trajectory file at `path` as a dict; TrajectoryFileError for an unreadable file, one
    that is not JSON, or one of another format."""
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise TrajectoryFileError(f"{path}: not a readable trajectory file ({error})") from error
    if not isinstance(record, dict) or record.get("format") != TRAJECTORY_FORMAT:
        found = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise TrajectoryFileError(f"{path}: format is {found!r}, expected {TRAJECTORY_FORMAT!r}")
    return record
