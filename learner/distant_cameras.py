"""Distant cameras for the coverage replay (paper, appendix on memory replay: replay "allows for
training the model with more complex camera configurations, for example by evaluating the
surface coverage gains of distant camera poses stored into the memory"; the main text: the
poses and depth maps are stored "in order to recompute supervision values for surface coverage
gain when sampling from the Memory").

A coverage item is one step t of a trajectory: its inputs are the state at t's start and its own
cameras are the current one and the n frames captured on the way to the next pose, all close to
each other and along one direction, so they teach little about ranking candidates that look in
different directions. With `distant_steps` = K, the item also gets the pose frames (the last
frame, a grid pose like the candidates) of steps t - K .. t + K of the same trajectory, those
committed, with their pseudo-GT gains counted again against S_t exactly as the explorer counts
its own (models.surface_gain): the frames of later steps see what t had not seen (a gain the
camera would have had by flying there directly), those of earlier steps are in S_t already
(near-zero gains: a visited direction). The self-supervision stays RGB-only: the counts use the
trajectory's own reconstructed S_t rows, as stored.

The step's coverage rows must then hold every proxy a distant camera may draw: the explorer
stores all proxies above the occupancy threshold (`explorer.coverage_proxies: all`), which
macarons_launch.plan requires when K > 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from memory_store import newest_step, read_frames, read_rows, read_slot_array, still_held
from memory_store.batch import Batch, RaggedArray
from models.surface_gain import surface_gain


@dataclass(frozen=True)
class DistantCameras:
    """Distant cameras of one coverage item: world_T_cam (D, 4, 4) float32 (normalised) and
    their pseudo-GT gains target (D,) float32 against the item's S_t; D may be 0."""

    world_T_cam: np.ndarray
    target: np.ndarray


NONE = DistantCameras(np.zeros((0, 4, 4), dtype=np.float32), np.zeros(0, dtype=np.float32))


def distant_steps_of(step: int, newest: int, steps: int) -> list[int]:
    """The steps t - K .. t + K but t itself, clipped to 0 .. newest."""
    return [d for d in range(max(0, step - steps), min(step + steps, newest) + 1) if d != step]


def step_gains(surface_xyz: np.ndarray, surface_frame: np.ndarray, step: int, frames_per_step: int,
               frames: list[int], minimum: np.ndarray, maximum: np.ndarray, epsilon: float) -> np.ndarray:
    """(len(frames),) gains of the frames (memory frame indices) against S_t, the rows of the
    frames before step `step` (frame 0, the start frame, then frames 1 .. step * n), from a
    trajectory's stored S_t rows surface_xyz (R, 3) and the frame of each, surface_frame (R,)."""
    surface_frame = np.asarray(surface_frame)
    wanted_rows = np.flatnonzero(np.isin(surface_frame, frames))
    wanted_frames = surface_frame[wanted_rows]
    queries = np.asarray(surface_xyz[wanted_rows], dtype=np.float64)
    # Not a prefix of the rows: step 0 stores the start frame's rows among its own, in Z-order.
    s_t = np.asarray(surface_xyz[surface_frame <= step * frames_per_step])
    if len(queries) and len(s_t):
        # Only S_t's points near the frames' can be within epsilon of them.
        low, high = queries.min(axis=0) - epsilon, queries.max(axis=0) + epsilon
        s_t = s_t[np.all((s_t >= low) & (s_t <= high), axis=1)]
    tree = cKDTree(np.asarray(s_t, dtype=np.float64)) if len(s_t) else None
    return np.array([surface_gain(queries[wanted_frames == f], tree, minimum, maximum, epsilon) for f in frames],
                    dtype=np.float32).reshape(len(frames))


def item_distant_cameras(store, batch: Batch, i: int, steps: int, epsilon: float) -> DistantCameras:
    """The distant cameras of item i of a coverage batch (NONE when the slot was reused while
    reading, or when the trajectory has no other committed step). Five reads: the commit table,
    the rows, one range of frames, the box and the table again (the seqlock check)."""
    ids, n = batch.ids, store.settings.frames_per_step
    explorer, slot, generation, step = (int(ids.explorer_id[i]), int(ids.slot[i]), int(ids.generation[i]),
                                        int(ids.step[i]))
    newest = newest_step(store, explorer, slot, generation)
    distant = [] if newest is None else distant_steps_of(step, newest, steps)
    if not distant:
        return NONE
    frames = [(d + 1) * n for d in distant]
    rows = read_rows(store, explorer, slot, ("surface_xyz", "surface_frame"), max(distant + [step]))
    poses = read_frames(store, explorer, slot, "world_T_cam", frames[0], frames[-1] + 1)[np.array(frames) - frames[0]]
    box = read_slot_array(store, explorer, slot, "box") / float(read_slot_array(store, explorer, slot, "scale")[0])
    if not still_held(store, explorer, slot, generation):
        return NONE
    target = step_gains(rows["surface_xyz"], rows["surface_frame"], step, n, frames, box[0], box[1], epsilon)
    return DistantCameras(np.asarray(poses, dtype=np.float32), target)


def with_distant_cameras(store, batch: Batch, steps: int, epsilon: float) -> Batch:
    """The coverage batch with ragged arrays distant_world_T_cam (D_i, 4, 4) and distant_target
    (D_i,) per item (learner.replay.coverage_item_gains appends them to the step's cameras)."""
    per_item = [item_distant_cameras(store, batch, i, steps, epsilon) for i in range(batch.size)]
    splits = np.concatenate([[0], np.cumsum([len(d.target) for d in per_item])]).astype(np.int64)
    ragged = {
        "distant_world_T_cam": RaggedArray(np.concatenate([NONE.world_T_cam] + [d.world_T_cam for d in per_item]),
                                           splits),
        "distant_target": RaggedArray(np.concatenate([NONE.target] + [d.target for d in per_item]), splits),
    }
    return Batch(kind=batch.kind, arrays=batch.arrays, ragged={**batch.ragged, **ragged}, ids=batch.ids)
