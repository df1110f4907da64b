"""Names and fixed tables of the on-disk layout (no I/O here).

<root>/                       attrs["macarons_memory"]: layout version, schema, settings
  explorer_000/
    _commit   (K+1, 5) int64  one row per slot: the commit markers, written last;
                              row K: totals over the explorer's life (see TOTAL_*)
    slot_00/ .. slot_{K-1}/   attrs: trajectory meta (scene, seed, ...)
      _steps  (S, 4 + G) int64  per step: explorer_id, trajectory, step,
                                weights_version, end offset of each append group
      <schema arrays>         frame arrays: ((S + 1) * n, ...), frame f at row f + n - 1,
                              so that step s's n frames fill chunk s + 1 and frame 0
                              ends chunk 0 (frame_row)
      _pack_<pack>            uint8, one row = the bytes of its members' rows (pack_members)

The commit table lives apart from the data it guards. It is one chunk per
explorer, written whole (an atomic file replace on local stores) by that
explorer's writer only, so a reader gets every slot's marker in one read.

Every chunk of every array (commit and step tables included) ends with a crc32c
checksum (zarr's `crc32c` codec, after compression), and the writer stores every
chunk it writes, even one of zeros (ARRAY_CONFIG), so a reader can tell a missing
chunk from zeros (memory_store/integrity.py).
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np
from zarr.codecs import BloscCodec, Crc32cCodec, TransposeCodec, ZstdCodec
from zarr.codecs import Delta as DeltaCodec

from memory_store.codecs import BitDeltaCodec, GreenDeltaCodec
from memory_store.schema import ArraySpec, Schema, StoreSettings

STAMP_KEY = "macarons_memory"
COMMIT = "_commit"
STEPS = "_steps"

# Columns of the commit table.
GENERATION = 0  # times the slot was opened; bumped BEFORE any data of a new trajectory is written
TRAJECTORY = 1  # trajectory id held by the slot (-1: never used)
COMMITTED = 2  # steps whose data is complete and visible
COMPLETE = 3  # 1 once end_trajectory() was called
BEGIN_WEIGHTS = 4  # weights version when the trajectory began (frame 0)
COMMIT_COLUMNS = 5
# Columns of the totals row (row K), counted over every trajectory ever written, dropped
# ones included, so a learner can rate-limit against inserts.
TOTAL_STEPS = 0  # steps committed
TOTAL_TRAJECTORIES = 1  # trajectories begun

# Columns of a slot's step table; append-group end offsets follow.
STEP_EXPLORER, STEP_TRAJECTORY, STEP_INDEX, STEP_WEIGHTS = 0, 1, 2, 3
STEP_FIXED_COLUMNS = 4


def append_end_column(schema, spec) -> int:
    """The step-table column holding, per step, the end offset of spec's append group."""
    return STEP_FIXED_COLUMNS + schema.append_groups.index(spec.append_group)

DEFAULT_APPEND_CHUNK_ROWS = 4096

# zarr leaves out a chunk that is all fill value (and deletes it if it was there): a reader
# could then not tell a lost chunk from zeros. Every array is written with this config.
ARRAY_CONFIG = {"write_empty_chunks": True}


def checksum() -> list:
    """The bytes-to-bytes codec(s) ending every chunk's encoding: a crc32c of the compressed
    bytes, which zarr verifies on every read (a flipped bit or a truncated file raises)."""
    return [Crc32cCodec()]


@contextlib.contextmanager
def quiet_numcodecs():
    """Silence zarr's note that numcodecs codecs (our delta predictor) are outside the zarr 3
    spec: this store is read by this package only."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Numcodecs codecs are not in the Zarr version 3")
        yield


def explorer_name(explorer_id: int) -> str:
    return f"explorer_{explorer_id:03d}"


def parse_explorer_name(name: str) -> int | None:
    prefix = "explorer_"
    if name.startswith(prefix) and name[len(prefix):].isdigit():
        return int(name[len(prefix):])
    return None


def slot_name(slot: int) -> str:
    return f"slot_{slot:02d}"


def empty_commit_table(slots: int) -> np.ndarray:
    table = np.zeros((slots + 1, COMMIT_COLUMNS), dtype=np.int64)
    table[:slots, TRAJECTORY] = -1
    return table


def frame_row(settings: StoreSettings, frame):
    """Row of frame `frame` (int or array) in a frame array: frames chunk per step."""
    return frame + settings.frames_per_step - 1


def frame_rows(settings: StoreSettings, first: int, stop: int) -> slice:
    """Rows of frames first .. stop - 1."""
    return slice(frame_row(settings, first), frame_row(settings, stop))


def array_shape(spec: ArraySpec, settings: StoreSettings) -> tuple[int, ...]:
    if spec.kind == "slot":
        return spec.row_shape
    rows = {
        "frame": (settings.steps_per_trajectory + 1) * settings.frames_per_step,
        "step": settings.steps_per_trajectory,
        "append": spec.capacity,
    }[spec.kind]
    return (rows, *spec.row_shape)


def array_chunks(spec: ArraySpec, settings: StoreSettings) -> tuple[int, ...]:
    shape = array_shape(spec, settings)
    if spec.kind == "frame":
        return (settings.frames_per_step, *spec.row_shape)
    if spec.kind == "step":
        return (1, *spec.row_shape)
    default = shape[0] if spec.kind == "slot" else DEFAULT_APPEND_CHUNK_ROWS
    rows = min(spec.chunk_rows or default, shape[0])
    return (rows, *shape[1:])


def pack_name(pack: str) -> str:
    return f"_pack_{pack}"


def pack_spec(schema: Schema, pack: str) -> ArraySpec:
    """The uint8 array that stores a pack: one row of all its members' row bytes."""
    members = schema.packs[pack]
    first = members[0]
    row_bytes = sum(m.np_dtype.itemsize * int(np.prod(m.row_shape, dtype=np.int64)) for m in members)
    return ArraySpec(f"pack_{pack}", first.kind, (row_bytes,), "uint8", first.codec, capacity=first.capacity,
                     chunk_rows=first.chunk_rows, append_group=first.append_group if first.kind == "append" else "")


def pack_members(schema: Schema, pack: str) -> list[tuple[ArraySpec, int, int]]:
    """(member, byte offset, byte count) of each member within a packed row."""
    out, offset = [], 0
    for m in schema.packs[pack]:
        size = m.np_dtype.itemsize * int(np.prod(m.row_shape, dtype=np.int64))
        out.append((m, offset, size))
        offset += size
    return out


def stored_arrays(schema: Schema) -> list[tuple[str, ArraySpec]]:
    """(zarr array name, spec) of every array a slot holds: unpacked schema arrays, then packs."""
    out = [(spec.name, spec) for spec in schema.arrays if not spec.pack]
    return out + [(pack_name(p), pack_spec(schema, p)) for p in schema.packs]


def stored_typesize(spec: ArraySpec) -> int:
    """Blosc's shuffle unit for a stored array: a byte row of an append array (a packed
    record, packed bits) shuffles by byte position within the row."""
    row_bytes = int(np.prod(spec.row_shape, dtype=np.int64)) * spec.np_dtype.itemsize
    if spec.kind == "append" and spec.np_dtype == np.uint8 and 1 < row_bytes <= 255:
        return row_bytes
    return spec.np_dtype.itemsize


def pack_rows(schema: Schema, pack: str, values: dict, lead: tuple[int, ...]) -> np.ndarray:
    """(*lead, row bytes) uint8: members' values (*lead, *row_shape), already of their dtypes."""
    parts = [np.ascontiguousarray(values[m.name]).reshape(*lead, -1).view(np.uint8) for m, _, _ in
             pack_members(schema, pack)]
    return np.concatenate(parts, axis=-1)


def unpack_rows(schema: Schema, pack: str, packed: np.ndarray) -> dict[str, np.ndarray]:
    """Inverse of pack_rows: member name -> (*lead, *row_shape) of its dtype."""
    lead = packed.shape[:-1]
    return {m.name: (np.ascontiguousarray(packed[..., offset:offset + size])
                     .view(m.np_dtype).reshape(*lead, *m.row_shape))
            for m, offset, size in pack_members(schema, pack)}


def zarr_codecs(spec: ArraySpec, typesize: int | None = None) -> tuple[list, list]:
    """(filters, compressors) for zarr.create_array from the spec's codec (typesize: blosc's
    shuffle unit, the dtype's size by default); the compressors end with the checksum."""
    codec = spec.codec
    filters: list = []
    if codec.transpose is not None:
        # Row axes are permuted; the leading row axis (if any) stays first.
        lead = 0 if spec.kind == "slot" else 1
        order = tuple(range(lead)) + tuple(lead + i for i in codec.transpose)
        filters.append(TransposeCodec(order=order))
    if codec.predictor == "delta":
        with quiet_numcodecs():
            filters.append(DeltaCodec(dtype=spec.np_dtype.str))
    elif codec.predictor in ("bitdelta", "bitdelta_rows"):
        filters.append(BitDeltaCodec(axis=-1 if codec.predictor == "bitdelta" else 0))
    elif codec.predictor == "greendelta":
        lead = 0 if spec.kind == "slot" else 1
        colour = len(spec.row_shape) - 1
        position = codec.transpose.index(colour) if codec.transpose is not None else colour
        filters.append(GreenDeltaCodec(channel_axis=lead + position))
    if codec.compressor == "none":
        compressors: list = []
    elif codec.compressor == "zstd":
        compressors = [ZstdCodec(level=codec.level)]
    else:
        cname = codec.compressor.split("-", 1)[1]
        compressors = [
            BloscCodec(
                cname=cname,
                clevel=min(codec.level, 9),
                shuffle=codec.shuffle,
                typesize=typesize or spec.np_dtype.itemsize,
            )
        ]
    return filters, compressors + checksum()
