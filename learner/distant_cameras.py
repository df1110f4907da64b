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

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from memory_store import newest_step, read_frames, read_rows, read_slot_array, still_held
from memory_store.batch import Batch, RaggedArray
from models.surface_gain import in_box, surface_gain, voxel_keys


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


class DistantCameraCache:
    """The distant cameras of coverage items, each gain counted once per (trajectory, step).

    A step's rows, pose frames and box never change while its slot holds the same trajectory
    generation, so the gain of step d's pose frame against S_t is counted the first time an item
    of step t asks for it and kept: an item then costs one commit-table read (which steps are
    committed) instead of five reads and a KD-tree. Rows, poses and the box of a trajectory are
    read again only when an item asks for a step committed after they were read (the trajectory
    an explorer is still flying). Pose frames of steps before t are in S_t, hence their gain is
    exactly 0 (a point is at distance 0 < epsilon from itself): they are not counted.
    The least recently used trajectories are dropped beyond `capacity`.
    """

    def __init__(self, store, steps: int, epsilon: float, capacity: int = 32):
        if epsilon <= 0:
            raise ValueError(f"epsilon must be > 0, got {epsilon}")
        self.store, self.steps, self.epsilon, self.capacity = store, int(steps), float(epsilon), int(capacity)
        self._trajectories: OrderedDict[tuple[int, int, int], _TrajectoryGains] = OrderedDict()

    def item(self, ids, i: int) -> DistantCameras:
        """The distant cameras of item i of a batch whose ids are `ids` (NONE when the slot was
        reused while reading, or when the trajectory has no other committed step)."""
        key = (int(ids.explorer_id[i]), int(ids.slot[i]), int(ids.generation[i]))
        step = int(ids.step[i])
        cached = self._trajectories.get(key)
        newest = cached.through if cached is not None and cached.through >= step + self.steps else \
            newest_step(self.store, *key)
        distant = [] if newest is None else distant_steps_of(step, newest, self.steps)
        if not distant:
            return NONE
        if cached is None or cached.through < distant[-1]:
            cached = _TrajectoryGains.read(self.store, *key, newest)
            if cached is None:
                self._trajectories.pop(key, None)
                return NONE
            self._trajectories[key] = cached
        self._trajectories.move_to_end(key)
        while len(self._trajectories) > self.capacity:
            self._trajectories.popitem(last=False)
        return DistantCameras(cached.poses[distant], cached.gains(step, distant, self.epsilon))

    def with_distant_cameras(self, batch: Batch) -> Batch:
        """The coverage batch with ragged arrays distant_world_T_cam (D_i, 4, 4) and
        distant_target (D_i,) per item (learner.replay.coverage_item_gains appends them to the
        step's cameras)."""
        per_item = [self.item(batch.ids, i) for i in range(batch.size)]
        splits = np.concatenate([[0], np.cumsum([len(d.target) for d in per_item])]).astype(np.int64)
        ragged = {
            "distant_world_T_cam": RaggedArray(np.concatenate([NONE.world_T_cam] + [d.world_T_cam for d in per_item]),
                                               splits),
            "distant_target": RaggedArray(np.concatenate([NONE.target] + [d.target for d in per_item]), splits),
        }
        return Batch(kind=batch.kind, arrays=batch.arrays, ragged={**batch.ragged, **ragged}, ids=batch.ids)


class _TrajectoryGains:
    """One trajectory's stored rows, pose frames (steps 0 .. through) and box, read under the
    seqlock, and what was counted from them.

    S_t is the rows of frames 0 .. t n, i.e. of row groups -1 (the start frame) .. t - 1 (step
    s's frames s n + 1 .. (s + 1) n). A point of step d's pose frame is new against S_t when it
    is in the box and no row of groups <= t - 1 is within epsilon: when the first group that has
    one, its `first_cover`, is >= t. Each group gets its own small KD-tree, built once and only
    asked when its bounding box comes within epsilon of the query points (most steps look
    elsewhere), so that first_cover of a pose frame serves every t that asks for it with the same
    strict `< epsilon` test as models.surface_gain.
    """

    def __init__(self, through: int, rows: dict, poses: np.ndarray, box: np.ndarray, frames_per_step: int):
        self.through, self.poses, self.box, self.n = through, poses, box, frames_per_step
        self.xyz = np.asarray(rows["surface_xyz"], dtype=np.float64)
        frame = np.asarray(rows["surface_frame"], dtype=np.int64)
        # Rows by frame: frame f's rows are order[starts[f]:starts[f + 1]].
        self.order = np.argsort(frame, kind="stable")
        self.starts = np.searchsorted(frame[self.order], np.arange((through + 1) * frames_per_step + 2))
        # Bounding box of each group -1 .. through (empty groups: an inverted box no query meets).
        groups = through + 2
        self.group_low = np.full((groups, 3), np.inf)
        self.group_high = np.full((groups, 3), -np.inf)
        group = np.where(frame == 0, -1, (frame + frames_per_step - 1) // frames_per_step - 1)
        np.minimum.at(self.group_low, group + 1, self.xyz)
        np.maximum.at(self.group_high, group + 1, self.xyz)
        self._trees: dict[int, cKDTree] = {}
        self._covers: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    @classmethod
    def read(cls, store, explorer: int, slot: int, generation: int, through: int) -> _TrajectoryGains | None:
        """Steps 0 .. through of the trajectory; None when the slot was reused while reading."""
        n = store.settings.frames_per_step
        rows = read_rows(store, explorer, slot, ("surface_xyz", "surface_frame"), through)
        poses = read_frames(store, explorer, slot, "world_T_cam", n, (through + 1) * n + 1)[::n]
        box = read_slot_array(store, explorer, slot, "box") / float(read_slot_array(store, explorer, slot, "scale")[0])
        if not still_held(store, explorer, slot, generation):
            return None
        return cls(through, rows, np.asarray(poses, dtype=np.float32), box, n)

    def _tree(self, group: int) -> cKDTree:
        """The KD-tree of one group's rows."""
        if group not in self._trees:
            first, stop = (0, 1) if group < 0 else (group * self.n + 1, (group + 1) * self.n + 1)
            self._trees[group] = cKDTree(self.xyz[self.order[self.starts[first]:self.starts[stop]]])
        return self._trees[group]

    def _first_cover(self, step: int, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
        """(voxel keys, first_cover) of the in-box points of step `step`'s pose frame."""
        if step not in self._covers:
            frame = (step + 1) * self.n
            points = self.xyz[self.order[self.starts[frame]:self.starts[frame + 1]]]
            points = points[in_box(points, self.box[0], self.box[1])]
            first = np.full(len(points), step, dtype=np.int64)      # only t <= step - 1 ask
            if len(points):
                low, high = points.min(axis=0) - epsilon, points.max(axis=0) + epsilon
                near = np.all(self.group_low[:step + 1] <= high, axis=1) & np.all(self.group_high[:step + 1] >= low,
                                                                                axis=1)
                open_ = np.arange(len(points))
                for group in np.flatnonzero(near) - 1:
                    if not open_.size:
                        break
                    distance, _ = self._tree(int(group)).query(points[open_], k=1, distance_upper_bound=epsilon)
                    hit = np.isfinite(distance)
                    first[open_[hit]] = group
                    open_ = open_[~hit]
            self._covers[step] = (voxel_keys(points, np.asarray(self.box[0], dtype=np.float64), epsilon), first)
        return self._covers[step]

    def gains(self, step: int, distant: list[int], epsilon: float) -> np.ndarray:
        """(len(distant),) float32 gains of the distant steps' pose frames against S_step."""
        out = np.zeros(len(distant), dtype=np.float32)
        for number, d in enumerate(distant):
            if d > step:
                keys, first = self._first_cover(d, epsilon)
                out[number] = np.unique(keys[first >= step]).size
        return out
