"""A tiny schema and deterministic content for the memory store tests.

Every value stored is a pure function of (explorer, trajectory, step, array name), so a
reader can check any item it gets against what must have been written.
"""

from __future__ import annotations

import zlib

import numpy as np

from memory_store import ArraySpec, Codec, MemoryWriter, Schema, StepArrays, StoreSettings, TrajectoryMeta

H, W, P, Q = 6, 8, 50, 10
SETTINGS = StoreSettings(slots_per_explorer=3, steps_per_trajectory=5, frames_per_step=2,
                         shaping={"image_size": [W, H], "proxy_points": P, "preset": "test"})
SCHEMA = Schema(version=1, arrays=(
    ArraySpec("proxy", "slot", (P, 3), "float32"),
    ArraySpec("rgb", "frame", (H, W, 3), "uint8", Codec(predictor="delta", transpose=(2, 0, 1), shuffle="noshuffle")),
    ArraySpec("depth", "frame", (H, W), "float16", Codec(compressor="zstd", level=3)),
    ArraySpec("pose", "frame", (4, 4), "float32"),
    ArraySpec("occ_index", "step", (Q,), "int32"),
    ArraySpec("occ_value", "step", (Q,), "float16"),
    ArraySpec("history", "step", (Q, 13), "uint8", Codec(shuffle="bitshuffle")),
    ArraySpec("surface_xyz", "append", (3,), "float16", capacity=200, chunk_rows=16, append_group="surface"),
    ArraySpec("surface_step", "append", (), "int16", capacity=200, chunk_rows=16, append_group="surface"),
))


def _rng(*key) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(repr(key).encode()))


def value(name: str, shape, dtype, *key) -> np.ndarray:
    rng = _rng(name, *key)
    dtype = np.dtype(dtype)
    if dtype.kind in "iu":
        return rng.integers(0, 120, size=shape).astype(dtype)
    return rng.normal(size=shape).astype(dtype)


def frame_arrays(explorer: int, trajectory: int, frame: int) -> dict[str, np.ndarray]:
    return {s.name: value(s.name, s.row_shape, s.dtype, explorer, trajectory, frame) for s in SCHEMA.of_kind("frame")}


def slot_arrays(explorer: int, trajectory: int) -> dict[str, np.ndarray]:
    return {s.name: value(s.name, s.row_shape, s.dtype, explorer, trajectory) for s in SCHEMA.of_kind("slot")}


def appended_rows(explorer: int, trajectory: int, step: int) -> int:
    return int(_rng("count", explorer, trajectory, step).integers(0, 30))


def step_record(explorer: int, trajectory: int, step: int, weights_version: int = 0) -> StepArrays:
    n = SETTINGS.frames_per_step
    frames = [frame_arrays(explorer, trajectory, f) for f in range(step * n + 1, (step + 1) * n + 1)]
    k = appended_rows(explorer, trajectory, step)
    return StepArrays(
        explorer_id=explorer, trajectory=trajectory, step=step, weights_version=weights_version,
        frames={s.name: np.stack([f[s.name] for f in frames]) for s in SCHEMA.of_kind("frame")},
        row={s.name: value(s.name, s.row_shape, s.dtype, explorer, trajectory, step) for s in SCHEMA.of_kind("step")},
        append={
            "surface_xyz": value("surface_xyz", (k, 3), "float16", explorer, trajectory, step),
            "surface_step": np.full(k, step, dtype=np.int16),
        },
    )


def surface_as_of(explorer: int, trajectory: int, step: int) -> dict[str, np.ndarray]:
    """The append arrays' content after `step` (inclusive), computed independently of the store."""
    records = [step_record(explorer, trajectory, s) for s in range(step + 1)]
    return {name: np.concatenate([r.append[name] for r in records]) for name in ("surface_xyz", "surface_step")}


def begin(writer: MemoryWriter, weights_version: int = 0) -> int:
    trajectory = writer.next_trajectory
    return writer.begin_trajectory(
        TrajectoryMeta(writer.explorer_id, scene=f"scene_{trajectory}", seed=trajectory,
                       weights_version=weights_version),
        slot_arrays(writer.explorer_id, trajectory),
        frame_arrays(writer.explorer_id, trajectory, 0),
    )


def write_trajectory(writer: MemoryWriter, steps: int | None = None, end: bool = True, weights_version: int = 0) -> int:
    trajectory = begin(writer, weights_version)
    for step in range(SETTINGS.steps_per_trajectory if steps is None else steps):
        writer.write_step(step_record(writer.explorer_id, trajectory, step, weights_version))
    if end:
        writer.end_trajectory()
    return trajectory
