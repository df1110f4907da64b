"""Atomic learner checkpoints: a torch file written beside its target, then renamed.

A reader sees the previous checkpoint or the new one, never a partial file (os.replace
is atomic on one file system); `latest.pt` in the checkpoint folder is the one to resume.

Checkpoints hold tensors and plain data only (dicts, lists, tuples, str, int, float, bool,
None) and are read with ``torch.load(weights_only=True)``: a run folder may come from
anyone, and a full unpickle of its `latest.pt` would run whatever code the file carries.
A new checkpoint is read back that way before it replaces the previous one, so a state
that would not load again is refused when it is saved, not when the run is resumed.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

FORMAT = "macarons-learner-checkpoint/1"
LATEST = "latest.pt"


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable or of another format (message names the file)."""


def plain(value):
    """`value` with numpy arrays and scalars as lists and Python numbers, so that
    weights_only=True can read it back (numpy's bit-generator states carry them for some
    generators; tuples stay tuples, as random.setstate needs)."""
    if isinstance(value, dict):
        return {key: plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(plain(item) for item in value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def save_checkpoint(state: dict, path: str | Path) -> Path:
    """Write `state` (a mapping of tensors / plain values) atomically to path."""
    from models.weights_file import load_error_reason

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(temporary, "wb") as handle:
        torch.save({"format": FORMAT, **state}, handle)
        handle.flush()
        os.fsync(handle.fileno())
    try:
        torch.load(temporary, map_location="cpu", weights_only=True)
    except Exception as error:
        temporary.unlink()
        raise CheckpointError(f"checkpoint {path} not written: the state would not load back with "
                              f"weights_only=True ({load_error_reason(error)})") from error
    os.replace(temporary, path)
    return path


def load_checkpoint(path: str | Path) -> dict:
    """The checkpoint's state, read with weights_only=True; CheckpointError (naming the file and
    the reason, in one line) for a missing, damaged, foreign or code-carrying file."""
    from models.weights_file import load_error_reason

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for a damaged or unsafe file
        raise CheckpointError(f"checkpoint {path} cannot be read with weights_only=True: "
                              f"{load_error_reason(error)}") from error
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a learner checkpoint (format {FORMAT!r} expected)")
    return state
