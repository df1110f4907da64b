"""The step-record contract: what one NBV step of an explorer leaves for the learner, and the
MACARONS memory schema that stores it. The explorer writes it (workers/explorer.py:
build_step_record) and the learner replays it (learner/replay.py), neither importing the other.

Shapes: n = frames_per_step, H x W image, P proxies, Q = occupancy_queries,
B = ceil(E * A / 8) bytes of packed camera history, k / j / c rows appended.
Everything is in normalised units (world lengths / box diagonal).

How the learner replays the three networks from a trajectory slot:
- depth: frames (rgb, world_T_cam) of the step and the m frames before it
  (frame 0 is the start frame; its own sources, the initial flight, are not stored).
- occupancy: queries proxy_xyz[query_index[:query_count]] with targets
  query_occupancy; inputs as of the step's start: surface S'_t =
  surface_xyz[filtered_row[:inputs_filtered_rows]], the queries' histories
  query_history[:query_count], view space of view_world_T_cam (models.view_inputs, the
  builder acting uses too).
- coverage: cameras coverage_world_T_cam (the current camera first, whose
  target is 0, then the n captured frames) with targets coverage_target;
  inputs: the proxies proxy_xyz[coverage_index] with coverage_occupancy (as predicted
  when planning) and coverage_history, the step's own rows. They are every proxy that
  models.coverage_sampling.sample_in_frustums can draw for those cameras (inside a
  frustum within the sensor range, occupancy above the threshold; see
  workers.step_record.coverage_candidates), in proxy order, so the replayed gains are those
  of all P proxies (tests/learner/test_replay_subsets.py).
- the newest committed step's proxy_carving updates the targets of queries stored by
  earlier steps (learner.replay.newest_occupancy_targets).
S_t's rows are stored per step in Z-order (workers.step_record.StoredSurfaceOrder) and
filtered_row names stored rows, so S'_t comes back point for point and in the explorer's
order. The small step arrays are stored as one pack (one chunk per step); readers see the
named arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from memory_store.records import StepArrays
from memory_store.schema import ArraySpec, Codec, Schema, StoreSettings

# 2: slot array "up"; 3: query_history (Q) and the coverage rows replace the (P,) occupancy
# and histories, packs, frames chunked per step.
SCHEMA_VERSION = 3


@dataclass(frozen=True)
class StepRecord:
    """One NBV step of one trajectory.

    explorer_id, trajectory, step, weights_version: ints, who wrote it with which weights.
    rgb: (n, H, W, 3) uint8 captured frames, flight order (last: the new pose frame).
    depth: (n, H, W) float16 their depth as used (predicted; 0 where none).
    world_T_cam: (n, 4, 4) float32 their poses.
    view_world_T_cam: (4, 4) float32 the camera the step decided from (view space).
    pose_index: (2,) int64 current and chosen pose-grid index.
    margin: (1,) float32 carving margin of the step.
    inputs_surface_rows, inputs_filtered_rows: (1,) int64, S_t / S'_t rows that were the
      inputs of this step (the state at its start).
    query_index: (Q,) int32 supervised proxies (-1 padding); query_count: (1,) int64.
    query_occupancy: (Q,) uint8 pseudo-GT occupancy after carving with the step's frames.
    query_history: (Q, B) uint8 packed camera histories of the queries at the step's start
      (zeros past query_count).
    proxy_carving: (P,) uint8 carved state of every proxy after the step (0 never seen,
      1 empty, 2 occupied): the newest committed step updates the targets of queries
      stored by earlier steps (paper: "update the value of points already stored").
    coverage_world_T_cam: (n + 1, 4, 4) float32; coverage_target: (n + 1,) float32.
    surface_xyz: (k, 3) float32 new S_t rows (stored in Z-order,
      workers.step_record.StoredSurfaceOrder); surface_frame: (k,) int32 frame of each row.
    filtered_row: (j,) int32 stored S_t rows that joined S'_t during this step.
    coverage_index: (c,) int32 proxies the coverage replay can draw
      (workers.step_record.coverage_candidates), increasing; coverage_occupancy: (c,) float16
      their occupancy predicted at the step's start; coverage_history: (c, B) uint8 their
      packed histories then.
    """

    explorer_id: int
    trajectory: int
    step: int
    weights_version: int
    rgb: np.ndarray
    depth: np.ndarray
    world_T_cam: np.ndarray
    view_world_T_cam: np.ndarray
    pose_index: np.ndarray
    margin: np.ndarray
    inputs_surface_rows: np.ndarray
    inputs_filtered_rows: np.ndarray
    query_index: np.ndarray
    query_count: np.ndarray
    query_occupancy: np.ndarray
    query_history: np.ndarray
    proxy_carving: np.ndarray
    coverage_world_T_cam: np.ndarray
    coverage_target: np.ndarray
    surface_xyz: np.ndarray
    surface_frame: np.ndarray
    filtered_row: np.ndarray
    coverage_index: np.ndarray
    coverage_occupancy: np.ndarray
    coverage_history: np.ndarray

    def to_memory(self) -> StepArrays:
        """The memory store's generic record of this step (its named frame / row / append arrays)."""
        return StepArrays(
            explorer_id=int(self.explorer_id), trajectory=int(self.trajectory), step=int(self.step),
            weights_version=int(self.weights_version),
            frames={name: getattr(self, name) for name in FRAME_FIELDS},
            row={name: getattr(self, name) for name in ROW_FIELDS},
            append={name: getattr(self, name) for name in APPEND_FIELDS},
        )

    @classmethod
    def from_memory(cls, record: StepArrays) -> "StepRecord":
        values = {**record.frames, **record.row, **record.append}
        missing = [f.name for f in fields(cls) if f.name not in values and f.name not in ID_FIELDS]
        if missing:
            raise KeyError(f"memory step record lacks {missing}")
        return cls(explorer_id=record.explorer_id, trajectory=record.trajectory, step=record.step,
                   weights_version=record.weights_version,
                   **{name: np.asarray(values[name]) for name in FRAME_FIELDS + ROW_FIELDS + APPEND_FIELDS})


ID_FIELDS = ("explorer_id", "trajectory", "step", "weights_version")
FRAME_FIELDS = ("rgb", "depth", "world_T_cam")
ROW_FIELDS = ("view_world_T_cam", "pose_index", "margin", "inputs_surface_rows",
              "inputs_filtered_rows", "query_index", "query_count", "query_occupancy", "query_history",
              "proxy_carving", "coverage_world_T_cam", "coverage_target")
APPEND_FIELDS = ("surface_xyz", "surface_frame", "filtered_row", "coverage_index", "coverage_occupancy",
                 "coverage_history")


@dataclass(frozen=True)
class Trajectory0:
    """What begins a trajectory slot.

    proxy_xyz: (P, 3) float32; box: (2, 3) float64 scene box in world units;
    scale: (1,) float64 box diagonal (world = normalised * scale); K: (3, 3) float64;
    up: (3,) float32 unit up vector of the scene in world axes (rotation augmentation turns
    replayed 3D inputs about it);
    frame 0 (the start frame): rgb (H, W, 3) uint8, depth (H, W) float16, world_T_cam (4, 4) float32.
    """

    proxy_xyz: np.ndarray
    box: np.ndarray
    scale: np.ndarray
    K: np.ndarray
    up: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray
    world_T_cam: np.ndarray

    def slot_arrays(self) -> dict:
        return {"proxy_xyz": self.proxy_xyz, "box": self.box, "scale": self.scale, "K": self.K, "up": self.up}

    def frame0(self) -> dict:
        return {"rgb": self.rgb, "depth": self.depth, "world_T_cam": self.world_T_cam}


@dataclass(frozen=True)
class MemoryCodecs:
    """The codecs of the MACARONS schema, by kind of content (all lossless).

    images: RGB frames; depth: float16 predicted depth; cloud: S_t points (appended in
    image order); bits: packed histories and carving states; records: the step pack and
    the coverage rows; default: everything else (poses, indices)."""

    images: Codec
    depth: Codec
    cloud: Codec
    bits: Codec
    records: Codec
    default: Codec


def _blosc(cname: str, level: int, shuffle: str, **kwargs) -> Codec:
    return Codec(compressor=f"blosc-{cname}", level=level, shuffle=shuffle, **kwargs)


def blosc_codecs(cname: str, level: int, predictors: bool) -> MemoryCodecs:
    """One blosc compressor and level for every array; predictors: green/row deltas on RGB and
    bit deltas on depth and the cloud (fewer bytes, some speed), else plain shuffles."""
    if predictors:
        images = _blosc(cname, level, "noshuffle", predictor="greendelta", transpose=(2, 0, 1))
        depth = _blosc(cname, level, "shuffle", predictor="bitdelta")
        cloud = _blosc(cname, level, "shuffle", predictor="bitdelta_rows")
    else:
        images, depth, cloud = (_blosc(cname, level, "noshuffle"), _blosc(cname, level, "bitshuffle"),
                                _blosc(cname, level, "shuffle"))
    return MemoryCodecs(images=images, depth=depth, cloud=cloud, bits=_blosc(cname, level, "bitshuffle"),
                        records=_blosc(cname, level, "shuffle"), default=_blosc(cname, level, "shuffle"))


# What the explorer ships with (benchmarks/bench_memory.py compares it with alternatives).
SHIPPED_CODECS = blosc_codecs("zstd", 1, predictors=True)
COVERAGE_CHUNK_ROWS = 1 << 14
SURFACE_CHUNK_ROWS = 1 << 14


def macarons_schema(height: int, width: int, frames_per_step: int, proxies: int, occupancy_queries: int,
                    history_bins: int, surface_capacity: int, steps: int,
                    codecs: MemoryCodecs = SHIPPED_CODECS) -> Schema:
    """The memory schema of MACARONS trajectories (sizes from the explorer config).

    One step writes: one chunk per frame array (its n frames), the step pack (every step
    array but proxy_carving), proxy_carving, and the rows it appends to the surface,
    filtered and coverage groups (whose chunks several steps share)."""
    n, packed = frames_per_step, (history_bins + 7) // 8
    c = codecs
    step = dict(codec=c.records, pack="step")
    coverage = dict(capacity=steps * proxies, chunk_rows=min(COVERAGE_CHUNK_ROWS, steps * proxies),
                    append_group="coverage", own_rows=True)
    # Apart, not packed: increasing indices compress 14x with a delta predictor and the
    # history bits ~20x bit-shuffled by row, against 3.6x for the three packed together.
    increasing = replace(c.default, predictor="delta")
    surface = dict(capacity=surface_capacity, chunk_rows=min(SURFACE_CHUNK_ROWS, surface_capacity),
                   append_group="surface")
    return Schema(version=SCHEMA_VERSION, arrays=(
        ArraySpec("proxy_xyz", "slot", (proxies, 3), "float32", c.default),
        ArraySpec("box", "slot", (2, 3), "float64"),
        ArraySpec("scale", "slot", (1,), "float64"),
        ArraySpec("K", "slot", (3, 3), "float64"),
        ArraySpec("up", "slot", (3,), "float32"),
        ArraySpec("rgb", "frame", (height, width, 3), "uint8", c.images),
        ArraySpec("depth", "frame", (height, width), "float16", c.depth),
        ArraySpec("world_T_cam", "frame", (4, 4), "float32", c.default),
        ArraySpec("view_world_T_cam", "step", (4, 4), "float32", **step),
        ArraySpec("pose_index", "step", (2,), "int64", **step),
        ArraySpec("margin", "step", (1,), "float32", **step),
        ArraySpec("inputs_surface_rows", "step", (1,), "int64", **step),
        ArraySpec("inputs_filtered_rows", "step", (1,), "int64", **step),
        ArraySpec("query_index", "step", (occupancy_queries,), "int32", **step),
        ArraySpec("query_count", "step", (1,), "int64", **step),
        ArraySpec("query_occupancy", "step", (occupancy_queries,), "uint8", **step),
        ArraySpec("query_history", "step", (occupancy_queries, packed), "uint8", **step),
        ArraySpec("coverage_world_T_cam", "step", (n + 1, 4, 4), "float32", **step),
        ArraySpec("coverage_target", "step", (n + 1,), "float32", **step),
        ArraySpec("proxy_carving", "step", (proxies,), "uint8", c.bits),
        ArraySpec("surface_xyz", "append", (3,), "float32", c.cloud, **surface),
        ArraySpec("surface_frame", "append", (), "int32", c.default, **surface),
        ArraySpec("filtered_row", "append", (), "int32", c.default, capacity=surface_capacity,
                  append_group="filtered"),
        ArraySpec("coverage_index", "append", (), "int32", increasing, **coverage),
        ArraySpec("coverage_occupancy", "append", (), "float16", c.default, **coverage),
        ArraySpec("coverage_history", "append", (packed,), "uint8", c.bits, **coverage),
    ))


def surface_capacity_of(config, height: int, width: int) -> int:
    """Rows of S_t one trajectory may need (ExplorerConfig.surface_capacity or its bound)."""
    if config.surface_capacity:
        return int(config.surface_capacity)
    frames = config.initial_frames + 1 + config.steps * config.frames_per_step
    return frames * int(config.point_fraction * height * width)


def macarons_store_settings(config, height: int, width: int, slots_per_explorer: int,
                            preset: str = "") -> StoreSettings:
    """StoreSettings stamped in a MACARONS memory (what shapes its data)."""
    return StoreSettings(
        slots_per_explorer=slots_per_explorer, steps_per_trajectory=config.steps,
        frames_per_step=config.frames_per_step,
        shaping={"image_size": [int(width), int(height)], "proxies": int(config.proxies),
                 "occupancy_queries": int(config.occupancy_queries),
                 "surface_capacity": surface_capacity_of(config, height, width), "preset": preset})


def explorer_schema(config, models, height: int, width: int, codecs: MemoryCodecs = SHIPPED_CODECS) -> Schema:
    """macarons_schema from an ExplorerConfig and a ModelsConfig."""
    return macarons_schema(height, width, config.frames_per_step, config.proxies,
                           config.occupancy_queries, models.history.num_bins,
                           surface_capacity_of(config, height, width), config.steps, codecs)


def read_step(store, explorer_id: int, slot: int, step: int) -> StepRecord:
    """Rebuild a committed step's StepRecord from a memory store's arrays (for checks and tools;
    the learner samples through memory_store.MemorySampler)."""
    from memory_store.reading import read_step as read_memory_step

    return StepRecord.from_memory(read_memory_step(store, explorer_id, slot, step))
