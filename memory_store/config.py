"""Typed, validated configuration of the memory store (the `memory:` section of a preset)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from macarons_config.errors import ConfigError
from macarons_config.readers import Section, text
from memory_store.schema import COMPRESSORS, SHUFFLES, Codec

_SECTION = "memory"
_KEYS = ("url", "slots_per_explorer", "compressor", "prefetch_depth", "batch_timeout_s", "cache_slots",
         "background_writer", "portable")


@dataclass(frozen=True)
class MemoryConfig:
    """Settings of the memory store.

    url: where the store lives (a local path or any zarr store URL); None: <run_dir>/memory.zarr.
    slots_per_explorer: K, trajectories kept per explorer (the paper keeps the last 10).
    codec: default codec of arrays whose schema entry does not pick one.
    prefetch_depth: batches the sampler builds ahead per (kind, batch size); 0: none.
    batch_timeout_s: bound on one sample() call.
    cache_slots: slots whose constant data (proxy points, step tables) the sampler caches.
    background_writer: explorers store steps from a thread of theirs (MemoryWriter background).
    portable: a memory created by this run encodes every chunk with Zarr v3 core codecs only
      (Schema.portable: no predictor), so any Zarr v3 reader opens it, for more bytes.
    """

    slots_per_explorer: int = 10
    codec: Codec = field(default_factory=Codec)
    prefetch_depth: int = 2
    batch_timeout_s: float = 30.0
    cache_slots: int = 64
    url: str | None = None
    background_writer: bool = True
    portable: bool = False

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> "MemoryConfig":
        section = Section(d, _SECTION, _KEYS)
        return cls(
            slots_per_explorer=section.integer("slots_per_explorer", 10, minimum=1),
            codec=_codec(section.section("compressor", ("name", "level", "shuffle"))),
            prefetch_depth=section.integer("prefetch_depth", 2, minimum=0),
            batch_timeout_s=section.number("batch_timeout_s", 30.0, low=0, low_open=True),
            cache_slots=section.integer("cache_slots", 64, minimum=1),
            url=section.optional(text, "url", what="a non-empty string or null"),
            background_writer=section.boolean("background_writer", True),
            portable=section.boolean("portable", False),
        )

    @classmethod
    def from_cfg(cls, cfg: Mapping[str, Any]) -> "MemoryConfig":
        """From the whole composed config as a plain dict (its `memory` section)."""
        return cls.from_dict(cfg.get("memory"))


def _codec(section: Section) -> Codec:
    name = section.choice("name", COMPRESSORS, "blosc-zstd")
    shuffle = section.choice("shuffle", SHUFFLES, "shuffle")
    level = section.integer("level", 3, minimum=0, maximum=22)
    if name.startswith("blosc") and level > 9:
        raise ConfigError(section.key("level"), f"blosc levels are 0..9, got {level}")
    return Codec(compressor=name, level=level, shuffle=shuffle)
