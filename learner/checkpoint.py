"""Atomic learner checkpoints: a torch file written beside its target, then renamed.

A reader sees the previous checkpoint or the new one, never a partial file (os.replace
is atomic on one file system); `latest.pt` in the checkpoint folder is the one to resume.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

FORMAT = "macarons-learner-checkpoint/1"
LATEST = "latest.pt"


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable or of another format (message names the file)."""


def save_checkpoint(state: dict, path: str | Path) -> Path:
    """Write `state` (a mapping of tensors / plain values) atomically to path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(temporary, "wb") as handle:
        torch.save({"format": FORMAT, **state}, handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, path)
    return path


def load_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # torch raises many types for a damaged file
        raise CheckpointError(f"checkpoint {path} cannot be read: {error!r}") from error
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a learner checkpoint (format {FORMAT!r} expected)")
    return state
