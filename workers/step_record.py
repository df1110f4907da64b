"""What one NBV step leaves for the learner, and the MACARONS memory schema that stores it.

Shapes: n = frames_per_step, H x W image, P proxies, Q = occupancy_queries,
B = ceil(E * A / 8) bytes of packed camera history, k / j rows appended.
Everything is in normalised units (world lengths / box diagonal).

How the learner replays the three networks from a trajectory slot:
- depth: frames (rgb, world_T_cam) of the step and the m frames before it
  (frame 0 is the start frame; its own sources, the initial flight, are not stored).
- occupancy: queries proxy_xyz[query_index[:query_count]] with targets
  query_occupancy; inputs as of the step's start: surface S'_t =
  surface_xyz[filtered_row[:inputs_filtered_rows]], histories proxy_history,
  view space of view_world_T_cam.
- coverage: cameras coverage_world_T_cam (the current camera first, whose
  target is 0, then the n captured frames) with targets coverage_target;
  inputs proxy_xyz, proxy_occupancy (as predicted when planning), proxy_history.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from memory_store.records import StepRecord as MemoryStepRecord
from memory_store.schema import ArraySpec, Codec, Schema, StoreSettings

SCHEMA_VERSION = 2  # 2: slot array "up"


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
    proxy_occupancy: (P,) float16 occupancy predicted at the step's start.
    proxy_history: (P, B) uint8 packed camera histories at the step's start.
    query_index: (Q,) int32 supervised proxies (-1 padding); query_count: (1,) int64.
    query_occupancy: (Q,) uint8 pseudo-GT occupancy after carving with the step's frames.
    proxy_carving: (P,) uint8 carved state of every proxy after the step (0 never seen,
      1 empty, 2 occupied): the newest committed step updates the targets of queries
      stored by earlier steps (paper: "update the value of points already stored").
    coverage_world_T_cam: (n + 1, 4, 4) float32; coverage_target: (n + 1,) float32.
    surface_xyz: (k, 3) float32 new S_t rows; surface_frame: (k,) int32 frame of each row.
    filtered_row: (j,) int32 S_t rows that joined S'_t during this step.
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
    proxy_occupancy: np.ndarray
    proxy_history: np.ndarray
    query_index: np.ndarray
    query_count: np.ndarray
    query_occupancy: np.ndarray
    proxy_carving: np.ndarray
    coverage_world_T_cam: np.ndarray
    coverage_target: np.ndarray
    surface_xyz: np.ndarray
    surface_frame: np.ndarray
    filtered_row: np.ndarray

    def to_memory(self) -> MemoryStepRecord:
        """The memory store's generic record (frames / row / append arrays)."""
        return MemoryStepRecord(
            explorer_id=int(self.explorer_id), trajectory=int(self.trajectory), step=int(self.step),
            weights_version=int(self.weights_version),
            frames={name: getattr(self, name) for name in FRAME_FIELDS},
            row={name: getattr(self, name) for name in ROW_FIELDS},
            append={name: getattr(self, name) for name in APPEND_FIELDS},
        )

    @classmethod
    def from_memory(cls, record: MemoryStepRecord) -> "StepRecord":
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
              "inputs_filtered_rows", "proxy_occupancy", "proxy_history", "query_index",
              "query_count", "query_occupancy", "proxy_carving", "coverage_world_T_cam", "coverage_target")
APPEND_FIELDS = ("surface_xyz", "surface_frame", "filtered_row")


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


def macarons_schema(height: int, width: int, frames_per_step: int, proxies: int, occupancy_queries: int,
                    history_bins: int, surface_capacity: int) -> Schema:
    """The memory schema of MACARONS trajectories (sizes from the explorer config)."""
    n, packed = frames_per_step, (history_bins + 7) // 8
    images = Codec(predictor="delta", transpose=(2, 0, 1), shuffle="noshuffle")
    bits = Codec(compressor="blosc-zstd", level=3, shuffle="bitshuffle")
    return Schema(version=SCHEMA_VERSION, arrays=(
        ArraySpec("proxy_xyz", "slot", (proxies, 3), "float32"),
        ArraySpec("box", "slot", (2, 3), "float64"),
        ArraySpec("scale", "slot", (1,), "float64"),
        ArraySpec("K", "slot", (3, 3), "float64"),
        ArraySpec("up", "slot", (3,), "float32"),
        ArraySpec("rgb", "frame", (height, width, 3), "uint8", images),
        ArraySpec("depth", "frame", (height, width), "float16", Codec(compressor="zstd", level=3)),
        ArraySpec("world_T_cam", "frame", (4, 4), "float32"),
        ArraySpec("view_world_T_cam", "step", (4, 4), "float32"),
        ArraySpec("pose_index", "step", (2,), "int64"),
        ArraySpec("margin", "step", (1,), "float32"),
        ArraySpec("inputs_surface_rows", "step", (1,), "int64"),
        ArraySpec("inputs_filtered_rows", "step", (1,), "int64"),
        ArraySpec("proxy_occupancy", "step", (proxies,), "float16"),
        ArraySpec("proxy_history", "step", (proxies, packed), "uint8", bits),
        ArraySpec("query_index", "step", (occupancy_queries,), "int32"),
        ArraySpec("query_count", "step", (1,), "int64"),
        ArraySpec("query_occupancy", "step", (occupancy_queries,), "uint8", bits),
        ArraySpec("proxy_carving", "step", (proxies,), "uint8", bits),
        ArraySpec("coverage_world_T_cam", "step", (n + 1, 4, 4), "float32"),
        ArraySpec("coverage_target", "step", (n + 1,), "float32"),
        ArraySpec("surface_xyz", "append", (3,), "float32", capacity=surface_capacity,
                  append_group="surface"),
        ArraySpec("surface_frame", "append", (), "int32", capacity=surface_capacity,
                  append_group="surface"),
        ArraySpec("filtered_row", "append", (), "int32", capacity=surface_capacity,
                  append_group="filtered"),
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


def explorer_schema(config, models, height: int, width: int) -> Schema:
    """macarons_schema from an ExplorerConfig and a ModelsConfig."""
    return macarons_schema(height, width, config.frames_per_step, config.proxies,
                           config.occupancy_queries, models.history.num_bins,
                           surface_capacity_of(config, height, width))


def read_step(store, explorer_id: int, slot: int, step: int) -> StepRecord:
    """Rebuild a committed step's StepRecord from a memory store's arrays (for checks and tools;
    the learner samples through memory_store.MemorySampler)."""
    from memory_store import layout

    schema, settings = store.schema, store.settings
    prefix = f"{layout.explorer_name(explorer_id)}/{layout.slot_name(slot)}"
    committed = int(store.read_commit_table(explorer_id)[slot, layout.COMMITTED])
    if not 0 <= step < committed:
        raise IndexError(f"{prefix}: step {step} is not committed ({committed} steps are)")
    steps = store.open_array(f"{prefix}/{layout.STEPS}")[...]
    ids = steps[step, :layout.STEP_FIXED_COLUMNS]
    groups = schema.append_groups
    n = settings.frames_per_step

    def rows(name):
        spec = schema[name]
        column = layout.STEP_FIXED_COLUMNS + groups.index(spec.append_group)
        begin = int(steps[step - 1, column]) if step else 0
        return store.open_array(f"{prefix}/{name}")[begin:int(steps[step, column])]

    values = {name: store.open_array(f"{prefix}/{name}")[step * n + 1:(step + 1) * n + 1]
              for name in FRAME_FIELDS}
    values.update({name: store.open_array(f"{prefix}/{name}")[step] for name in ROW_FIELDS})
    values.update({name: rows(name) for name in APPEND_FIELDS})
    return StepRecord(explorer_id=int(ids[layout.STEP_EXPLORER]), trajectory=int(ids[layout.STEP_TRAJECTORY]),
                      step=int(ids[layout.STEP_INDEX]), weights_version=int(ids[layout.STEP_WEIGHTS]),
                      **values)
