"""Occupancy targets when the newest carving row of a trajectory is damaged: the targets stored
with the item's own step are kept (they were read and verified with it), with one warning."""

import logging
import shutil

import numpy as np

from learner.replay import newest_occupancy_targets, sampling_kinds
from memory_store import MemorySampler, MemoryStore


def test_a_damaged_newest_carving_row_keeps_the_stored_targets(tiny_memory, tmp_path, caplog):
    url = tmp_path / "memory.zarr"
    shutil.copytree(tiny_memory["url"], url)
    chunk = url / "explorer_000" / "slot_00" / "proxy_carving" / "c" / "2" / "0"   # step 2, the newest
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x01
    chunk.write_bytes(bytes(data))
    store = MemoryStore.open(url, read_only=True)
    sampler = MemorySampler(store, sampling_kinds(tiny_memory["models"].depth.num_sources), prefetch_depth=0)
    caplog.set_level(logging.WARNING, logger="learner.replay")
    batch = sampler.read("occupancy", 0, 0, 1)
    stored = batch.arrays["query_occupancy"]
    intact = MemoryStore.open(tiny_memory["url"], read_only=True)
    assert np.any(newest_occupancy_targets(intact, batch) != stored)     # intact, step 2's carving revises some
    for _ in range(2):
        np.testing.assert_array_equal(newest_occupancy_targets(store, batch), stored)
    warnings = [r.getMessage() for r in caplog.records if r.name == "learner.replay"]
    assert len(warnings) == 1 and "proxy_carving" in warnings[0] and "checksum" in warnings[0]
