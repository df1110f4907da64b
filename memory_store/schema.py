"""The schema of a memory store: named arrays of four kinds, their row shapes, dtypes and codecs.

The memory store knows nothing of MACARONS itself; the explorer defines the
concrete schema (proxy points, frames, occupancy rows, ...) and fills it.

Kinds of arrays, and the shape each takes inside one trajectory slot
(S = steps_per_trajectory, n = frames_per_step, F = 1 + S * n):
- ``slot``:   row_shape                 written once by begin_trajectory.
- ``frame``:  (F, *row_shape)           frame 0 by begin_trajectory, step s writes
                                        frames s*n+1 .. (s+1)*n; one chunk per step
                                        (frame 0 alone in the first).
- ``step``:   (S, *row_shape)           one row per step, one chunk per row.
- ``append``: (capacity, *row_shape)    each step appends a variable number of rows;
                                        arrays sharing an ``append_group`` grow together
                                        and the store keeps the end offset of every step.
                                        ``own_rows``: a reader of step t gets only the rows
                                        step t appended (per-step ragged data), else the
                                        rows as of step t.

Packs: arrays of kind ``step`` (or ``append`` of one group) that name the same ``pack``
are stored together as one uint8 array whose row is the concatenation of their rows'
bytes, so a step writes one chunk for all of them (zarr's cost per chunk, ~1 ms, is
what a step's many small arrays would otherwise pay). Readers see the named arrays.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Mapping

import numpy as np

KINDS = ("slot", "frame", "step", "append")
COMPRESSORS = ("none", "zstd", "blosc-zstd", "blosc-lz4")
SHUFFLES = ("noshuffle", "shuffle", "bitshuffle")
PREDICTORS = ("none", "delta", "bitdelta", "bitdelta_rows", "greendelta")
# The codecs of the Zarr v3 core specification: what a portable store's chunks use.
ZARR_V3_CORE_CODECS = ("bytes", "transpose", "blosc", "gzip", "zstd", "crc32c", "sharding_indexed")
# Bumped whenever the on-disk layout written by this package changes meaning.
# 2: frames chunked per step (frame f at row f + n - 1), packs.
# 3: every chunk ends with a crc32c checksum, and every chunk written is stored, an all-zero
#    one too, so that a chunk missing under a committed row is damage, not zeros.
LAYOUT_VERSION = 3


def _name_ok(name: str) -> bool:
    return bool(name) and name.replace("_", "a").isalnum() and not name.startswith("_") and name.isascii()


@dataclass(frozen=True)
class Codec:
    """How one array's chunks are encoded (lossless).

    compressor: one of COMPRESSORS; level: its level.
    shuffle: byte or bit shuffle inside blosc (ignored by plain zstd).
    predictor: "delta" stores differences of consecutive elements (integer dtypes only:
      wrapping integer arithmetic keeps it lossless); "bitdelta" stores zigzag-coded
      differences of the bit patterns along the last axis (any dtype, lossless; made for
      smooth float images such as predicted depth, see memory_store/codecs.py);
      "bitdelta_rows" the same between consecutive rows (axis 0 of a chunk: points
      appended in image order); "greendelta" (uint8 rows whose last axis is 3 colour
      channels): red and blue minus green, then differences along the chunk's last axis.
      All come after the optional transpose.
    transpose: an order of the row axes (e.g. (2, 0, 1) to store an (H, W, 3) image
      channel-first so that the delta runs along image rows), or None.
    """

    compressor: str = "blosc-zstd"
    level: int = 3
    shuffle: str = "shuffle"
    predictor: str = "none"
    transpose: tuple[int, ...] | None = None

    def __post_init__(self):
        if self.compressor not in COMPRESSORS:
            raise ValueError(f"codec compressor {self.compressor!r} is not one of {COMPRESSORS}")
        if self.shuffle not in SHUFFLES:
            raise ValueError(f"codec shuffle {self.shuffle!r} is not one of {SHUFFLES}")
        if self.predictor not in PREDICTORS:
            raise ValueError(f"codec predictor {self.predictor!r} is not one of {PREDICTORS}")
        if not isinstance(self.level, int) or not 0 <= self.level <= 22:
            raise ValueError(f"codec level must be an int in 0..22, got {self.level!r}")
        if self.transpose is not None:
            order = tuple(int(i) for i in self.transpose)
            if sorted(order) != list(range(len(order))):
                raise ValueError(f"codec transpose {self.transpose!r} is not a permutation")
            object.__setattr__(self, "transpose", order)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Codec":
        d = dict(d)
        if d.get("transpose") is not None:
            d["transpose"] = tuple(d["transpose"])
        unknown = set(d) - {"compressor", "level", "shuffle", "predictor", "transpose"}
        if unknown:
            raise ValueError(f"unknown codec field(s) {sorted(unknown)}")
        return cls(**d)


@dataclass(frozen=True)
class ArraySpec:
    """One named array of a slot.

    name: identifier ([A-Za-z0-9_], not starting with '_', which the store reserves).
    kind: one of KINDS.
    row_shape: shape of one row (of the whole array for kind "slot").
    dtype: numpy dtype string, e.g. "uint8", "float16".
    codec: how chunks are encoded.
    capacity: rows per slot, kind "append" only.
    chunk_rows: rows per chunk along axis 0 for kinds "append" and "slot" (0: whole array
      for "slot", 4096 for "append"); a chunk holds one step's frames (n), or one step row.
    append_group: arrays of kind "append" with the same group receive the same number of
      rows at each step and share end offsets (default: the array's own name).
    own_rows: kind "append" only: a reader of step t gets the rows step t appended, not
      every row as of step t.
    pack: kind "step" or "append" only: arrays with the same pack (and, for "append", the
      same append_group, own_rows and chunk_rows) are stored as one uint8 array; the pack
      is encoded with the codec of its first member, which may not transpose or predict.
    """

    name: str
    kind: str
    row_shape: tuple[int, ...]
    dtype: str
    codec: Codec = field(default_factory=Codec)
    capacity: int = 0
    chunk_rows: int = 0
    append_group: str = ""
    own_rows: bool = False
    pack: str = ""

    def __post_init__(self):
        if not _name_ok(self.name):
            raise ValueError(f"array name {self.name!r} must be [A-Za-z0-9_] and not start with '_'")
        if self.kind not in KINDS:
            raise ValueError(f"array {self.name!r}: kind {self.kind!r} is not one of {KINDS}")
        shape = tuple(int(s) for s in self.row_shape)
        if any(s <= 0 for s in shape):
            raise ValueError(f"array {self.name!r}: row_shape {self.row_shape!r} must be positive")
        if self.kind == "slot" and not shape:
            raise ValueError(f"array {self.name!r}: a slot array needs at least one axis")
        object.__setattr__(self, "row_shape", shape)
        try:
            dtype = np.dtype(self.dtype)
        except TypeError as err:
            raise ValueError(f"array {self.name!r}: dtype {self.dtype!r} is not a numpy dtype") from err
        if dtype.kind not in "biuf":
            raise ValueError(f"array {self.name!r}: dtype {dtype} must be bool, integer or float")
        object.__setattr__(self, "dtype", dtype.name)
        if self.codec.predictor == "delta" and dtype.kind not in "iu":
            raise ValueError(f"array {self.name!r}: the delta predictor is lossless only on integers")
        if self.codec.predictor == "greendelta" and (dtype != np.uint8 or not shape or shape[-1] != 3):
            raise ValueError(f"array {self.name!r}: greendelta needs uint8 rows whose last axis is 3 colours")
        if self.codec.transpose is not None and len(self.codec.transpose) != len(shape):
            raise ValueError(f"array {self.name!r}: transpose {self.codec.transpose} vs row_shape {shape}")
        if self.kind == "append":
            if self.capacity <= 0:
                raise ValueError(f"array {self.name!r}: an append array needs capacity > 0")
            object.__setattr__(self, "append_group", self.append_group or self.name)
        elif self.capacity or self.append_group:
            raise ValueError(f"array {self.name!r}: capacity/append_group apply to kind 'append' only")
        if self.chunk_rows < 0:
            raise ValueError(f"array {self.name!r}: chunk_rows must be >= 0")
        if self.own_rows and self.kind != "append":
            raise ValueError(f"array {self.name!r}: own_rows applies to kind 'append' only")
        if self.pack:
            if self.kind not in ("step", "append") or not _name_ok(self.pack):
                raise ValueError(f"array {self.name!r}: pack {self.pack!r} needs kind 'step' or 'append' "
                                 f"and a name of [A-Za-z0-9_]")

    @property
    def np_dtype(self) -> np.dtype:
        return np.dtype(self.dtype)

    def to_json(self) -> dict:
        d = asdict(self)
        d["row_shape"] = list(self.row_shape)
        d["codec"]["transpose"] = None if self.codec.transpose is None else list(self.codec.transpose)
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "ArraySpec":
        d = dict(d)
        d["codec"] = Codec.from_dict(d.get("codec", {}))
        d["row_shape"] = tuple(d["row_shape"])
        return cls(**d)


@dataclass(frozen=True)
class Schema:
    """The named arrays of every slot, with a version chosen by the schema's author."""

    version: int
    arrays: tuple[ArraySpec, ...]

    def __post_init__(self):
        object.__setattr__(self, "arrays", tuple(self.arrays))
        names = [a.name for a in self.arrays]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"schema names an array twice: {dupes}")
        if not any(a.kind == "frame" for a in self.arrays) and not any(a.kind == "step" for a in self.arrays):
            raise ValueError("schema needs at least one array of kind 'frame' or 'step'")
        for group in self.append_groups:
            caps = {a.capacity for a in self.arrays if a.kind == "append" and a.append_group == group}
            if len(caps) != 1:
                raise ValueError(f"append group {group!r} mixes capacities {sorted(caps)}")
            owns = {a.own_rows for a in self.arrays if a.kind == "append" and a.append_group == group}
            if len(owns) != 1:
                raise ValueError(f"append group {group!r} mixes own_rows")
        for pack, members in self.packs.items():
            kinds = {(m.kind, m.append_group, m.chunk_rows) for m in members}
            if len(kinds) != 1:
                raise ValueError(f"pack {pack!r} mixes kinds/append groups/chunk_rows {sorted(kinds)}")
            first = members[0].codec
            if first.predictor != "none" or first.transpose is not None:
                raise ValueError(f"pack {pack!r}: its codec (from {members[0].name!r}) may not transpose or predict")

    def __getitem__(self, name: str) -> ArraySpec:
        for spec in self.arrays:
            if spec.name == name:
                return spec
        raise KeyError(f"schema has no array {name!r} (it has {[a.name for a in self.arrays]})")

    def of_kind(self, kind: str) -> tuple[ArraySpec, ...]:
        return tuple(a for a in self.arrays if a.kind == kind)

    @property
    def packs(self) -> dict[str, tuple[ArraySpec, ...]]:
        """pack name -> its member arrays in schema order (their bytes' order in a packed row)."""
        out: dict[str, list[ArraySpec]] = {}
        for a in self.arrays:
            if a.pack:
                out.setdefault(a.pack, []).append(a)
        return {k: tuple(v) for k, v in out.items()}

    @property
    def append_groups(self) -> tuple[str, ...]:
        """Append groups in order of first appearance; their index is their column in the step table."""
        seen: list[str] = []
        for a in self.arrays:
            if a.kind == "append" and a.append_group not in seen:
                seen.append(a.append_group)
        return tuple(seen)

    def portable(self) -> "Schema":
        """The same arrays with every predictor dropped, so that each chunk is encoded with
        codecs of the Zarr v3 core specification only (transpose, bytes, blosc or zstd,
        crc32c): any Zarr v3 reader opens the store, with no codec of ours installed
        (`memory.portable`, docs/memory_store.md; it costs bytes, measured there)."""
        return Schema(version=self.version, arrays=tuple(
            replace(a, codec=replace(a.codec, predictor="none")) for a in self.arrays))

    def to_json(self) -> dict:
        return {"version": self.version, "arrays": [a.to_json() for a in self.arrays]}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Schema":
        return cls(version=int(d["version"]), arrays=tuple(ArraySpec.from_json(a) for a in d["arrays"]))


@dataclass(frozen=True)
class StoreSettings:
    """Settings that shape a store, stamped in it and compared when it is opened again.

    slots_per_explorer: K, the ring of the last K trajectories of each explorer.
    steps_per_trajectory: S, NBV steps per trajectory.
    frames_per_step: n, frames captured per NBV step.
    shaping: other values that shape the data (image size, proxy count, preset...), as a
      mapping of name -> JSON scalar or list; compared field by field on open.
    """

    slots_per_explorer: int
    steps_per_trajectory: int
    frames_per_step: int
    shaping: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        for key in ("slots_per_explorer", "steps_per_trajectory", "frames_per_step"):
            value = getattr(self, key)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"store setting {key} must be an int >= 1, got {value!r}")
            object.__setattr__(self, key, int(value))
        if self.slots_per_explorer > 999:
            raise ValueError("store setting slots_per_explorer must be <= 999")
        # Round trip through JSON so that what is compared is what is stamped.
        object.__setattr__(self, "shaping", json.loads(json.dumps(dict(self.shaping), sort_keys=True)))

    def to_json(self) -> dict:
        return {
            "slots_per_explorer": self.slots_per_explorer,
            "steps_per_trajectory": self.steps_per_trajectory,
            "frames_per_step": self.frames_per_step,
            "shaping": dict(self.shaping),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "StoreSettings":
        return cls(**d)


def differences(stored: Mapping[str, Any], expected: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Every leaf where two JSON documents differ, as 'path: store has X, run has Y' lines."""
    out: list[str] = []
    if isinstance(stored, Mapping) and isinstance(expected, Mapping):
        for key in sorted(set(stored) | set(expected), key=str):
            path = f"{prefix}.{key}" if prefix else str(key)
            if key not in stored:
                out.append(f"{path}: missing in the store, run has {json.dumps(expected[key])}")
            elif key not in expected:
                out.append(f"{path}: store has {json.dumps(stored[key])}, missing in the run")
            else:
                out.extend(differences(stored[key], expected[key], path))
    elif stored != expected:
        out.append(f"{prefix}: store has {json.dumps(stored)}, run has {json.dumps(expected)}")
    return out


def schema_differences(stored: Schema, expected: Schema) -> list[str]:
    """Differences of two schemas keyed by array name (so reordering is not reported as noise)."""
    as_doc = lambda s: {"version": s.version, "arrays": {a.name: a.to_json() for a in s.arrays}}  # noqa: E731
    return differences(as_doc(stored), as_doc(expected), "schema")
