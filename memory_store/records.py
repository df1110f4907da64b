"""Records that cross from the explorer's process into the memory store."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np


@dataclass(frozen=True)
class TrajectoryMeta:
    """What begins a trajectory.

    explorer_id: the explorer writing it; scene: scene name; seed: the trajectory's seed;
    weights_version: version of the weights the explorer held at frame 0;
    attrs: any further JSON-serialisable facts (start pose index, ...), stored in the slot's attrs.
    """

    explorer_id: int
    scene: str
    seed: int
    weights_version: int
    attrs: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class StepArrays:
    """Everything one NBV step adds to a trajectory (n = frames_per_step), as the store's generic
    named arrays: what MemoryWriter writes and memory_store.read_step gives back. The store knows
    no field of MACARONS; the MACARONS step contract (macarons_contracts.step_record.StepRecord,
    its fields named and shaped) converts to and from this record (to_memory / from_memory).

    explorer_id, trajectory, step (0-based), weights_version: who wrote it, with which weights.
    frames: name -> (n, *row_shape) for every array of kind "frame" (frames s*n+1 .. (s+1)*n).
    row: name -> row_shape for every array of kind "step".
    append: name -> (k, *row_shape) for every array of kind "append"; k may differ between
      steps (and be 0) but is the same for all arrays of one append group.
    """

    explorer_id: int
    trajectory: int
    step: int
    weights_version: int
    frames: Mapping[str, np.ndarray] = field(default_factory=dict)
    row: Mapping[str, np.ndarray] = field(default_factory=dict)
    append: Mapping[str, np.ndarray] = field(default_factory=dict)
