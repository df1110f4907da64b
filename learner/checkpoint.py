"""Atomic learner checkpoints: a torch file written beside its target, then renamed.

A reader sees the previous checkpoint or the new one, never a partial file (os.replace
is atomic on one file system); `latest.pt` in the checkpoint folder is the one to resume.

Checkpoints hold tensors and plain data only (dicts, lists, tuples, str, int, float, bool,
None) and are read with ``torch.load(weights_only=True)``: a run folder may come from
anyone, and a full unpickle of its `latest.pt` would run whatever code the file carries.
A new checkpoint is read back that way before it replaces the previous one, so a state
that would not load again is refused when it is saved, not when the run is resumed.

Neither the checkpoint nor its temporary file is ever opened through a symbolic link
(macarons_config.safe_files): a link planted in a run folder would otherwise receive the
checkpoint's bytes, or hand the loader a file chosen by whoever planted it. A save that fails
(disk full) removes its temporary file and leaves the previous checkpoint as it was.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch

from macarons_config.safe_files import UnsafeFileError, atomic_writer, make_folder, open_file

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
    buffer = io.BytesIO()
    torch.save({"format": FORMAT, **state}, buffer)
    try:
        # Read back from the very bytes to be written, before they replace the previous checkpoint.
        torch.load(io.BytesIO(buffer.getvalue()), map_location="cpu", weights_only=True)
    except Exception as error:
        raise CheckpointError(f"checkpoint {path} not written: the state would not load back with "
                              f"weights_only=True ({load_error_reason(error)})") from error
    make_folder(path.parent)
    with atomic_writer(path, binary=True, what="a learner checkpoint") as handle:
        handle.write(buffer.getbuffer())
    return path


def load_checkpoint(path: str | Path) -> dict:
    """The checkpoint's state, read with weights_only=True; CheckpointError (naming the file and
    the reason, in one line) for a missing, damaged, foreign or code-carrying file."""
    from models.weights_file import load_error_reason

    path = Path(path)
    if not path.is_file() and not path.is_symlink():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        with open_file(path, "rb") as handle:
            state = torch.load(handle, map_location="cpu", weights_only=True)
    except UnsafeFileError as error:
        raise CheckpointError(str(error)) from error
    except Exception as error:  # torch raises many types for a damaged or unsafe file
        raise CheckpointError(f"checkpoint {path} cannot be read with weights_only=True: "
                              f"{load_error_reason(error)}") from error
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a learner checkpoint (format {FORMAT!r} expected)")
    return state
