"""The shared Zarr memory: schema, one writer per explorer, the learner's sampler. Its check
(memory_store.check: check_store, CheckReport, `python -m memory_store.check`) is imported from
its module, not from here, so that running it as a command does not import it twice."""

from memory_store.batch import Batch, BatchIds, RaggedArray, SamplingKind
from memory_store.config import MemoryConfig
from memory_store.errors import (
    DamagedStoreError,
    MemoryStoreError,
    NotAStoreError,
    RecordError,
    SampleTimeout,
    StoreAccessError,
    StoreMismatchError,
    WriterStateError,
)
from memory_store.reading import (
    newest_step,
    read_frames,
    read_held_step_array,
    read_rows,
    read_slot_array,
    read_step,
    read_step_array,
    still_held,
)
from memory_store.records import StepArrays, TrajectoryMeta
from memory_store.sampler import MemorySampler
from memory_store.schema import ArraySpec, Codec, Schema, StoreSettings
from memory_store.store import ExplorerStats, MemoryStore
from memory_store.writer import MemoryWriter

__all__ = [
    "ArraySpec", "Batch", "BatchIds", "Codec", "DamagedStoreError", "ExplorerStats",
    "MemoryConfig", "MemorySampler", "MemoryStore", "MemoryStoreError", "MemoryWriter", "NotAStoreError",
    "RaggedArray", "RecordError", "SampleTimeout", "SamplingKind", "Schema", "StepArrays", "StoreAccessError",
    "StoreMismatchError",
    "StoreSettings", "TrajectoryMeta", "WriterStateError", "newest_step", "read_frames",
    "read_held_step_array", "read_rows", "read_slot_array", "read_step", "read_step_array", "still_held",
]

