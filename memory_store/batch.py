"""What the sampler hands the learner: sampling kinds and typed batches."""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

MODES = ("window", "step")


@dataclass(frozen=True)
class SamplingKind:
    """How items of one kind (e.g. 'depth', 'occupancy', 'coverage') are drawn and read.

    mode "window": an item is a target frame f with `previous` frames before it and
      `following` frames after it, all committed and in one slot; `arrays` must be of kind
      "frame" and come back as (B, previous + 1 + following, *row_shape), target at index
      `previous`.
    mode "step": an item is one committed step s; `arrays` may be of any kind:
      step arrays -> (B, *row_shape); slot arrays -> (B, *row_shape); frame arrays -> the
      step's n frames (B, n, *row_shape); append arrays -> a RaggedArray of the rows as of
      step s (rows[:end[s]]), or the rows step s appended (rows[end[s - 1]:end[s]]) for
      arrays with own_rows.
    """

    mode: str
    arrays: tuple[str, ...]
    previous: int = 0
    following: int = 0

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"sampling mode {self.mode!r} is not one of {MODES}")
        object.__setattr__(self, "arrays", tuple(self.arrays))
        if not self.arrays:
            raise ValueError("a sampling kind needs at least one array")
        if self.previous < 0 or self.following < 0:
            raise ValueError("previous and following must be >= 0")
        if self.mode == "step" and (self.previous or self.following):
            raise ValueError("previous/following apply to mode 'window' only")


@dataclass(frozen=True)
class RaggedArray:
    """Rows of variable count per item, concatenated.

    values: (N, *row_shape), the rows of all items one after the other.
    row_splits: (B + 1,) int64, item i owns values[row_splits[i]:row_splits[i + 1]].
    """

    values: np.ndarray
    row_splits: np.ndarray

    def item(self, i: int) -> np.ndarray:
        return self.values[self.row_splits[i]:self.row_splits[i + 1]]

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.row_splits)


@dataclass(frozen=True)
class BatchIds:
    """Where each item of a batch comes from; every field is (B,).

    explorer_id, trajectory, slot, generation (of the slot when read), step (the NBV step;
    for a window, the step that captured the target frame, -1 for frame 0), frame (window
    target frame, -1 in mode "step"), weights_version (weights the explorer held when it
    captured that step), newest (True for the items added as the newest committed step of
    their explorer).
    """

    explorer_id: np.ndarray
    trajectory: np.ndarray
    slot: np.ndarray
    generation: np.ndarray
    step: np.ndarray
    frame: np.ndarray
    weights_version: np.ndarray
    newest: np.ndarray


@dataclass(frozen=True)
class Batch:
    """One sampled batch of B items of a kind: the newest committed item of each explorer
    (ids.newest, in explorer order) first, then the uniform draws, so B = explorers + the
    batch size asked for (fewer newest while an explorer has no item of the kind yet).

    arrays: name -> (B, ...) stacked arrays (see SamplingKind for each shape).
    ragged: name -> RaggedArray, for append arrays in mode "step".
    ids: per-item provenance.
    """

    kind: str
    arrays: Mapping[str, np.ndarray]
    ragged: Mapping[str, RaggedArray]
    ids: BatchIds

    def __post_init__(self):
        object.__setattr__(self, "arrays", MappingProxyType(dict(self.arrays)))
        object.__setattr__(self, "ragged", MappingProxyType(dict(self.ragged)))

    @property
    def size(self) -> int:
        return int(self.ids.explorer_id.shape[0])


@dataclass(frozen=True)
class SlotView:
    """The committed state of one slot as read from its explorer's commit table."""

    explorer_id: int
    slot: int
    generation: int
    trajectory: int
    committed: int
    begin_weights: int


def item_count(kind: SamplingKind, committed: int, frames_per_step: int) -> int:
    """How many items of `kind` a slot with `committed` steps offers."""
    if committed <= 0:
        return 0
    if kind.mode == "step":
        return committed
    last_frame = committed * frames_per_step
    return max(0, last_frame - kind.following - kind.previous + 1)


def item_index(kind: SamplingKind, ordinal: int) -> int:
    """The step (mode step) or target frame (mode window) of a slot's ordinal-th item."""
    return ordinal if kind.mode == "step" else ordinal + kind.previous


def frame_step(frame: int, frames_per_step: int) -> int:
    """The NBV step that captured a frame (-1 for the start frame)."""
    return (frame - 1) // frames_per_step


def newest_items(
    kind: SamplingKind,
    views: list[SlotView],
    frames_per_step: int,
    skip: frozenset[int] = frozenset(),
) -> list[tuple[SlotView, int, bool]]:
    """(slot, step-or-frame, True) for the newest committed item of each explorer (but those
    in `skip`), in explorer order: the last item of its newest trajectory that offers one."""
    newest: dict[int, SlotView] = {}
    for view in views:
        if view.explorer_id in skip or item_count(kind, view.committed, frames_per_step) == 0:
            continue
        if view.explorer_id not in newest or view.trajectory > newest[view.explorer_id].trajectory:
            newest[view.explorer_id] = view
    return [(view, item_index(kind, item_count(kind, view.committed, frames_per_step) - 1), True)
            for _, view in sorted(newest.items())]


def uniform_items(
    rng: np.random.Generator,
    kind: SamplingKind,
    views: list[SlotView],
    draws: int,
    frames_per_step: int,
) -> list[tuple[SlotView, int, bool]]:
    """(slot, step-or-frame, False) for `draws` uniform draws with replacement over every
    committed item of every slot; [] when there is none."""
    counts = np.array([item_count(kind, v.committed, frames_per_step) for v in views], dtype=np.int64)
    total = int(counts.sum())
    if total == 0 or draws <= 0:
        return []
    bounds = np.cumsum(counts)
    items = []
    for u in rng.integers(0, total, size=draws):
        which = int(np.searchsorted(bounds, u, side="right"))
        ordinal = int(u - (bounds[which] - counts[which]))
        items.append((views[which], item_index(kind, ordinal), False))
    return items


def draw_items(
    rng: np.random.Generator,
    kind: SamplingKind,
    views: list[SlotView],
    batch_size: int,
    frames_per_step: int,
    with_newest: bool = True,
) -> list[tuple[SlotView, int, bool]]:
    """The items of one batch: the newest item of each explorer (with_newest), then
    `batch_size` uniform draws over every committed item; the newest never take the place
    of a uniform draw (the paper adds the newly acquired data to the random samples)."""
    if not any(item_count(kind, v.committed, frames_per_step) for v in views):
        return []
    newest = newest_items(kind, views, frames_per_step) if with_newest else []
    return newest + uniform_items(rng, kind, views, batch_size, frames_per_step)
