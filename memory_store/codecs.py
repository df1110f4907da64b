"""A lossless predictor for smooth float images (predicted depth), as a zarr 3 codec.

Positive IEEE floats order like their bit patterns read as unsigned integers, so
neighbouring pixels of a smooth depth map have close bit patterns. Their difference
along image rows, zigzag-coded (small negatives become small positives), leaves
mostly-zero high bytes that shuffle + zstd compress far better than the floats
themselves (about 27 % fewer bytes on float16 predicted depth, see
benchmarks/bench_memory.py). Integer arithmetic wraps, so decoding is exact for every
bit pattern (NaN and infinities included).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import numpy as np
from zarr.abc.codec import ArrayArrayCodec
from zarr.core.array_spec import ArraySpec
from zarr.core.buffer import NDBuffer
from zarr.core.common import parse_named_configuration
from zarr.registry import register_codec

BITDELTA = "macarons.bitdelta"


def _unsigned(dtype: np.dtype) -> np.dtype:
    return np.dtype(f"<u{dtype.itemsize}").newbyteorder(dtype.byteorder if dtype.byteorder in "<>" else "=")


def bitdelta_encode(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Zigzag-coded differences of bit patterns along `axis`, in values' dtype."""
    bits = np.moveaxis(np.ascontiguousarray(values).view(_unsigned(values.dtype)), axis, -1)
    diff = bits.copy()
    diff[..., 1:] = bits[..., 1:] - bits[..., :-1]
    diff = np.ascontiguousarray(np.moveaxis(diff, -1, axis))
    signed = diff.view(np.dtype(f"i{values.dtype.itemsize}"))
    zigzag = (signed << 1) ^ (signed >> (8 * values.dtype.itemsize - 1))
    return zigzag.view(values.dtype)


def bitdelta_decode(encoded: np.ndarray, axis: int = -1) -> np.ndarray:
    """Inverse of bitdelta_encode."""
    unsigned = _unsigned(encoded.dtype)
    zigzag = np.ascontiguousarray(encoded).view(unsigned)
    diff = (zigzag >> 1) ^ (unsigned.type(0) - (zigzag & 1))
    return np.ascontiguousarray(np.cumsum(diff, axis=axis, dtype=unsigned)).view(encoded.dtype)


class _PredictorCodec(ArrayArrayCodec):
    """A lossless zarr array-to-array codec: `predict` / `unpredict` (numpy, one int
    parameter named PARAMETER) applied to every chunk, shape and dtype kept. Subclasses are
    frozen dataclasses that declare the parameter's field. (Not `encode` / `decode`: those
    are zarr's own batch methods.)"""

    is_fixed_size = True
    NAME = ""
    PARAMETER = ""

    def __init__(self, value: int):
        object.__setattr__(self, self.PARAMETER, int(value))

    @property
    def _parameter(self) -> int:
        return getattr(self, self.PARAMETER)

    @classmethod
    def from_dict(cls, data):
        _, configuration = parse_named_configuration(data, cls.NAME, require_configuration=False)
        return cls(**(configuration or {}))

    def to_dict(self) -> dict:
        return {"name": self.NAME, "configuration": {self.PARAMETER: self._parameter}}

    def resolve_metadata(self, chunk_spec: ArraySpec) -> ArraySpec:
        return chunk_spec

    def _encode_sync(self, chunk_array: NDBuffer, chunk_spec: ArraySpec) -> NDBuffer:
        encoded = self.predict(chunk_array.as_numpy_array(), self._parameter)
        return chunk_spec.prototype.nd_buffer.from_numpy_array(encoded)

    def _decode_sync(self, chunk_array: NDBuffer, chunk_spec: ArraySpec) -> NDBuffer:
        decoded = self.unpredict(chunk_array.as_numpy_array(), self._parameter)
        return chunk_spec.prototype.nd_buffer.from_numpy_array(decoded)

    # In a worker thread, not on zarr's event loop: numpy releases the GIL, so the chunks of
    # one step are predicted in parallel with each other and with blosc.
    async def _encode_single(self, chunk_array: NDBuffer, chunk_spec: ArraySpec) -> NDBuffer:
        return await asyncio.to_thread(self._encode_sync, chunk_array, chunk_spec)

    async def _decode_single(self, chunk_array: NDBuffer, chunk_spec: ArraySpec) -> NDBuffer:
        return await asyncio.to_thread(self._decode_sync, chunk_array, chunk_spec)

    def compute_encoded_size(self, input_byte_length: int, _chunk_spec: ArraySpec) -> int:
        return input_byte_length


@dataclass(frozen=True)
class BitDeltaCodec(_PredictorCodec):
    """bitdelta_encode along `axis` of every chunk (-1: along image rows; 0: between
    consecutive rows of an appended point cloud)."""

    NAME = BITDELTA
    PARAMETER = "axis"
    predict = staticmethod(bitdelta_encode)
    unpredict = staticmethod(bitdelta_decode)
    axis: int = -1

    def __init__(self, axis: int = -1):
        super().__init__(axis)


# Readers of a store find the codec by name in its metadata: importing memory_store registers it.
register_codec(BITDELTA, BitDeltaCodec)


GREENDELTA = "macarons.greendelta"


def greendelta_encode(values: np.ndarray, channel_axis: int) -> np.ndarray:
    """uint8 colour planes: red and blue minus green (mod 256), then differences along the last
    axis (image rows). Colour channels of a natural image move together, so their
    differences to green are small: ~15 % fewer bytes than the row delta alone on rendered
    RGB (benchmarks/bench_memory.py)."""
    x = np.moveaxis(np.ascontiguousarray(values), channel_axis, 0)
    y = np.empty_like(x)
    y[1] = x[1]
    y[0] = x[0] - x[1]
    y[2] = x[2] - x[1]
    d = y.copy()
    d[..., 1:] = y[..., 1:] - y[..., :-1]
    return np.ascontiguousarray(np.moveaxis(d, 0, channel_axis))


def greendelta_decode(encoded: np.ndarray, channel_axis: int) -> np.ndarray:
    """Inverse of greendelta_encode (uint8 arithmetic wraps, so it is exact)."""
    d = np.moveaxis(np.ascontiguousarray(encoded), channel_axis, 0)
    y = np.cumsum(d, axis=-1, dtype=np.uint8)
    x = np.empty_like(y)
    x[1] = y[1]
    x[0] = y[0] + y[1]
    x[2] = y[2] + y[1]
    return np.ascontiguousarray(np.moveaxis(x, 0, channel_axis))


@dataclass(frozen=True)
class GreenDeltaCodec(_PredictorCodec):
    """greendelta_encode of every uint8 chunk whose axis `channel_axis` holds the 3 colour
    channels."""

    NAME = GREENDELTA
    PARAMETER = "channel_axis"
    predict = staticmethod(greendelta_encode)
    unpredict = staticmethod(greendelta_decode)
    channel_axis: int = 1

    def __init__(self, channel_axis: int = 1):
        super().__init__(channel_axis)


register_codec(GREENDELTA, GreenDeltaCodec)
