"""Packs (several step or append arrays stored as one), own-rows append arrays, and frames
chunked per step: named values come back byte-equal, through the sampler and read_step."""

from pathlib import Path

import numpy as np
import pytest

from memory_store import (
    ArraySpec, Codec, MemorySampler, MemoryStore, MemoryWriter, SamplingKind, Schema, StepArrays,
    StoreSettings, TrajectoryMeta, read_step, read_step_array,
)
from memory_store.check import check_store

S, N = 4, 3
SETTINGS = StoreSettings(slots_per_explorer=2, steps_per_trajectory=S, frames_per_step=N)
SCHEMA = Schema(version=1, arrays=(
    ArraySpec("points", "slot", (5, 3), "float32"),
    ArraySpec("image", "frame", (4, 6), "uint8"),
    ArraySpec("pose", "step", (4, 4), "float32", pack="small"),
    ArraySpec("count", "step", (1,), "int64", pack="small"),
    ArraySpec("flags", "step", (7,), "uint8", Codec(shuffle="bitshuffle"), pack="small"),
    ArraySpec("big", "step", (9,), "float16"),
    ArraySpec("cloud", "append", (3,), "float32", capacity=100, chunk_rows=8, append_group="cloud"),
    ArraySpec("picked", "append", (), "int32", capacity=100, chunk_rows=8, append_group="picked",
              own_rows=True, pack="picks"),
    ArraySpec("picked_bits", "append", (2,), "uint8", capacity=100, chunk_rows=8, append_group="picked",
              own_rows=True, pack="picks"),
))


def record(step: int, trajectory: int = 0) -> StepArrays:
    rng = np.random.default_rng(10 * trajectory + step)
    k, j = int(rng.integers(0, 9)), int(rng.integers(0, 12))
    return StepArrays(
        explorer_id=0, trajectory=trajectory, step=step, weights_version=step,
        frames={"image": rng.integers(0, 255, (N, 4, 6)).astype(np.uint8)},
        row={"pose": rng.normal(size=(4, 4)).astype(np.float32), "count": np.array([k], np.int64),
             "flags": rng.integers(0, 2, 7).astype(np.uint8), "big": rng.normal(size=9).astype(np.float16)},
        append={"cloud": rng.normal(size=(k, 3)).astype(np.float32),
                "picked": rng.integers(-5, 1000, j).astype(np.int32),
                "picked_bits": rng.integers(0, 255, (j, 2)).astype(np.uint8)})


@pytest.fixture
def written(tmp_path):
    store = MemoryStore.create(tmp_path / "memory.zarr", SCHEMA, SETTINGS)
    writer = MemoryWriter(store, 0)
    frame0 = {"image": np.full((4, 6), 7, np.uint8)}
    writer.begin_trajectory(TrajectoryMeta(0, "s", 0, 0), {"points": np.ones((5, 3), np.float32)}, frame0)
    records = [record(s) for s in range(S)]
    for r in records:
        writer.write_step(r)
    writer.end_trajectory()
    return store, records, tmp_path / "memory.zarr"


def test_packs_own_rows_and_frames_round_trip(written):
    store, records, _ = written
    sampler = MemorySampler(store, {
        "step": SamplingKind("step", ("pose", "flags", "count", "big", "cloud", "picked", "picked_bits", "image")),
        "window": SamplingKind("window", ("image",), previous=1, following=1),
    }, prefetch_depth=0)
    for r in records:
        batch = sampler.read("step", 0, 0, r.step)
        for name, value in r.row.items():
            assert batch.arrays[name][0].tobytes() == value.tobytes() and batch.arrays[name][0].dtype == value.dtype
            assert read_step_array(store, 0, 0, name, r.step).tobytes() == value.tobytes()
        cloud_as_of = np.concatenate([q.append["cloud"] for q in records[:r.step + 1]])
        assert batch.ragged["cloud"].item(0).tobytes() == cloud_as_of.tobytes()
        for name in ("picked", "picked_bits"):  # own rows: only what this step appended
            assert batch.ragged[name].item(0).tobytes() == r.append[name].tobytes()
        assert batch.arrays["image"][0].tobytes() == r.frames["image"].tobytes()
        back = read_step(store, 0, 0, r.step)
        for group in ("frames", "row", "append"):
            for name, value in getattr(r, group).items():
                assert getattr(back, group)[name].tobytes() == value.tobytes(), name
    frames = [np.full((4, 6), 7, np.uint8)] + [f for r in records for f in r.frames["image"]]
    for target in range(1, S * N):
        window = sampler.read("window", 0, 0, target).arrays["image"][0]
        assert window.tobytes() == np.stack(frames[target - 1:target + 2]).tobytes()
    assert check_store(store.url).ok


def test_a_step_writes_one_chunk_per_frame_array_and_per_pack(written):
    _, _, path = written
    slot = Path(path) / "explorer_000" / "slot_00"

    def chunks(name):
        return sorted(p for p in (slot / name / "c").rglob("*") if p.is_file())

    assert len(chunks("image")) == S + 1                  # frame 0's chunk, then one per step
    assert len(chunks("_pack_small")) == S
    assert not (slot / "pose").exists() and not (slot / "picked").exists()


def test_pack_rules_are_checked():
    with pytest.raises(ValueError, match="may not transpose or predict"):
        Schema(version=1, arrays=(ArraySpec("a", "step", (4,), "uint8", Codec(predictor="delta"), pack="p"),
                                  ArraySpec("b", "step", (4,), "uint8", pack="p")))
    with pytest.raises(ValueError, match="mixes kinds"):
        Schema(version=1, arrays=(ArraySpec("a", "step", (4,), "uint8", pack="p"),
                                  ArraySpec("b", "append", (4,), "uint8", capacity=9, pack="p")))
    with pytest.raises(ValueError, match="own_rows applies"):
        ArraySpec("a", "step", (4,), "uint8", own_rows=True)
    with pytest.raises(ValueError, match="needs kind 'step' or 'append'"):
        ArraySpec("a", "frame", (4,), "uint8", pack="p")
