"""The bitdelta predictor is exact for every bit pattern and helps on smooth depth."""

import numpy as np
import pytest
from numcodecs import Blosc

from memory_store import ArraySpec, Codec, MemorySampler, MemoryStore, MemoryWriter, SamplingKind, Schema, StoreSettings
from memory_store.codecs import bitdelta_decode, bitdelta_encode
from memory_store.records import StepArrays, TrajectoryMeta


@pytest.mark.parametrize("dtype", ["float16", "float32", "int16", "uint8", "float64"])
def test_exact_for_every_bit_pattern(dtype):
    rng = np.random.default_rng(0)
    size = np.dtype(dtype).itemsize
    raw = rng.integers(0, 256, size=(7, 33 * size), dtype=np.uint8).view(dtype)  # NaNs and infs included
    for axis in (-1, 0):
        encoded = bitdelta_encode(raw, axis)
        assert encoded.dtype == raw.dtype and encoded.shape == raw.shape
        assert bitdelta_decode(encoded, axis).tobytes() == raw.tobytes()
    assert not np.array_equal(bitdelta_encode(raw, 0), bitdelta_encode(raw, -1))


def test_smooth_rows_become_small_numbers():
    ramp = np.linspace(10.0, 11.0, 64, dtype=np.float16)[None].repeat(3, 0)
    encoded = bitdelta_encode(ramp).view(np.uint16)
    steps = np.diff(ramp.view(np.uint16).astype(np.int64), axis=1)
    assert np.array_equal(encoded[:, 1:], 2 * steps)  # zigzag of a positive difference d is 2d
    x = np.linspace(0, 6, 256)
    depth = (20 + 5 * np.sin(x)[None, :] + 3 * np.cos(x)[:, None]).astype(np.float16)
    codec = Blosc("zstd", 5, Blosc.BITSHUFFLE)
    assert len(codec.encode(bitdelta_encode(depth))) < 0.8 * len(codec.encode(depth))


def test_stored_through_zarr_and_read_back_by_a_fresh_open(tmp_path):
    schema = Schema(version=1, arrays=(
        ArraySpec("depth", "frame", (5, 9), "float16", Codec(predictor="bitdelta", shuffle="bitshuffle")),
        ArraySpec("cloud", "append", (3,), "float16", Codec(predictor="bitdelta_rows"), capacity=8, chunk_rows=4),
    ))
    settings = StoreSettings(slots_per_explorer=1, steps_per_trajectory=2, frames_per_step=1)
    store = MemoryStore.create(tmp_path / "m.zarr", schema, settings)
    writer = MemoryWriter(store, 0)
    frames = np.random.default_rng(1).normal(size=(3, 5, 9)).astype(np.float16)
    cloud = np.random.default_rng(2).normal(size=(5, 3)).astype(np.float16)
    trajectory = writer.begin_trajectory(TrajectoryMeta(0, "s", 0, 0), {}, {"depth": frames[0]})
    for step, rows in enumerate((cloud[:3], cloud[3:])):
        writer.write_step(StepArrays(0, trajectory, step, 0, frames={"depth": frames[step + 1:step + 2]},
                                     append={"cloud": rows}))
    metadata = (tmp_path / "m.zarr" / "explorer_000" / "slot_00" / "depth" / "zarr.json").read_text()
    assert "macarons.bitdelta" in metadata
    sampler = MemorySampler(MemoryStore.open(tmp_path / "m.zarr", schema, settings),
                            {"w": SamplingKind("window", ("depth",), previous=1, following=1)}, prefetch_depth=0)
    assert sampler.read("w", 0, trajectory, 1).arrays["depth"][0].tobytes() == frames.tobytes()
    steps = MemorySampler(sampler.store, {"s": SamplingKind("step", ("cloud",))}, prefetch_depth=0)
    assert steps.read("s", 0, trajectory, 0).ragged["cloud"].item(0).tobytes() == cloud[:3].tobytes()
    assert steps.read("s", 0, trajectory, 1).ragged["cloud"].item(0).tobytes() == cloud.tobytes()


def test_greendelta_is_exact_and_helps_on_correlated_colours(tmp_path):
    from memory_store.codecs import greendelta_decode, greendelta_encode

    rng = np.random.default_rng(1)
    noise = rng.integers(0, 256, size=(2, 3, 5, 7), dtype=np.uint8)
    for axis in (1, 3):
        assert greendelta_decode(greendelta_encode(noise, axis), axis).tobytes() == noise.tobytes()
    # Channels sharing one texture (brightness) with small colour offsets: red/blue minus green
    # leaves the offsets, which compress far better than the channels' own row differences.
    texture = rng.integers(0, 200, size=(64, 96)).astype(np.int64)
    image = np.stack([texture + 20, texture, texture + 40 + rng.integers(0, 2, texture.shape)]).astype(np.uint8)
    codec = Blosc("zstd", 1, Blosc.NOSHUFFLE)
    row_delta = image.copy()
    row_delta[..., 1:] = image[..., 1:] - image[..., :-1]
    assert len(codec.encode(greendelta_encode(image[None], 1))) < 0.75 * len(codec.encode(row_delta))
    schema = Schema(version=1, arrays=(ArraySpec("rgb", "frame", (6, 8, 3), "uint8",
                                                 Codec(predictor="greendelta", transpose=(2, 0, 1))),))
    settings = StoreSettings(slots_per_explorer=1, steps_per_trajectory=1, frames_per_step=2)
    store = MemoryStore.create(tmp_path / "m.zarr", schema, settings)
    frames = rng.integers(0, 256, size=(3, 6, 8, 3), dtype=np.uint8)
    writer = MemoryWriter(store, 0)
    writer.begin_trajectory(TrajectoryMeta(0, "s", 0, 0), {}, {"rgb": frames[0]})
    writer.write_step(StepArrays(0, 0, 0, 0, frames={"rgb": frames[1:]}))
    from memory_store import read_frames
    assert read_frames(MemoryStore.open(tmp_path / "m.zarr"), 0, 0, "rgb", 0, 3).tobytes() == frames.tobytes()
    with pytest.raises(ValueError, match="greendelta"):
        ArraySpec("x", "frame", (6, 8), "uint8", Codec(predictor="greendelta"))


def test_a_plain_zarr_reader_opens_arrays_of_the_project_codecs_without_importing_it(tmp_path):
    """The codecs are registered through zarr's entry points (pyproject.toml): a Python that only
    imports zarr reads a memory's predictor-coded arrays, and finds the classes by name."""
    import subprocess
    import sys

    import zarr
    from zarr.codecs import BytesCodec

    from memory_store.codecs import BitDeltaCodec, GreenDeltaCodec

    rng = np.random.default_rng(3)
    depth = rng.random((4, 9, 16)).astype(np.float16)
    rgb = rng.integers(0, 256, size=(2, 3, 9, 16), dtype=np.uint8)
    group = zarr.open_group(tmp_path / "memory.zarr", mode="w")
    group.create_array("depth", shape=depth.shape, dtype=depth.dtype, chunks=(2, 9, 16),
                       filters=[BitDeltaCodec(axis=-1)], serializer=BytesCodec(), compressors=None)[:] = depth
    group.create_array("rgb", shape=rgb.shape, dtype=rgb.dtype, chunks=(1, 3, 9, 16),
                       filters=[GreenDeltaCodec(channel_axis=1)], serializer=BytesCodec(), compressors=None)[:] = rgb
    np.save(tmp_path / "depth.npy", depth)
    np.save(tmp_path / "rgb.npy", rgb)
    reader = (
        "import sys, numpy as np, zarr\n"
        f"g = zarr.open_group({str(tmp_path / 'memory.zarr')!r}, mode='r')\n"
        f"assert np.array_equal(g['depth'][:], np.load({str(tmp_path / 'depth.npy')!r}))\n"
        f"assert np.array_equal(g['rgb'][:], np.load({str(tmp_path / 'rgb.npy')!r}))\n"
        "print(sorted(type(c).__name__ for c in g['depth'].metadata.codecs + g['rgb'].metadata.codecs))\n"
    )
    done = subprocess.run([sys.executable, "-c", reader], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "BitDeltaCodec" in done.stdout and "GreenDeltaCodec" in done.stdout
