"""Typed, validated configuration of the memory store (the `memory:` section of a preset)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from macarons_config.errors import ConfigError
from memory_store.schema import COMPRESSORS, SHUFFLES, Codec

_SECTION = "memory"


def _int(d: Mapping, key: str, minimum: int, default=None) -> int:
    value = d.get(key, default)
    if value is None or isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{_SECTION}.{key}", f"must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{_SECTION}.{key}", f"must be >= {minimum}, got {value}")
    return value


def _float(d: Mapping, key: str, default=None) -> float:
    value = d.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ConfigError(f"{_SECTION}.{key}", f"must be a number > 0, got {value!r}")
    return float(value)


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
        d = dict(d or {})
        known = {"url", "slots_per_explorer", "compressor", "prefetch_depth", "batch_timeout_s", "cache_slots",
                 "background_writer", "portable"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"{_SECTION}.{unknown[0]}", f"unknown key (known: {sorted(known)})")
        background = d.get("background_writer", True)
        if not isinstance(background, bool):
            raise ConfigError(f"{_SECTION}.background_writer", f"must be true or false, got {background!r}")
        portable = d.get("portable", False)
        if not isinstance(portable, bool):
            raise ConfigError(f"{_SECTION}.portable", f"must be true or false, got {portable!r}")
        url = d.get("url")
        if url is not None and (not isinstance(url, str) or not url):
            raise ConfigError(f"{_SECTION}.url", f"must be a non-empty string or null, got {url!r}")
        return cls(
            slots_per_explorer=_int(d, "slots_per_explorer", 1, 10),
            codec=_codec(d.get("compressor") or {}),
            prefetch_depth=_int(d, "prefetch_depth", 0, 2),
            batch_timeout_s=_float(d, "batch_timeout_s", 30.0),
            cache_slots=_int(d, "cache_slots", 1, 64),
            url=url,
            background_writer=background,
            portable=portable,
        )

    @classmethod
    def from_cfg(cls, cfg: Any) -> "MemoryConfig":
        """From the whole composed config (an OmegaConf node or a dict with a `memory` key)."""
        section = cfg.get("memory") if hasattr(cfg, "get") else None
        if section is not None and not isinstance(section, Mapping):
            from omegaconf import OmegaConf  # only when given an OmegaConf node

            section = OmegaConf.to_container(section, resolve=True)
        return cls.from_dict(section)


def _codec(d: Mapping[str, Any]) -> Codec:
    key = f"{_SECTION}.compressor"
    if not isinstance(d, Mapping):
        raise ConfigError(key, f"must be a mapping with name/level/shuffle, got {d!r}")
    unknown = sorted(set(d) - {"name", "level", "shuffle"})
    if unknown:
        raise ConfigError(f"{key}.{unknown[0]}", "unknown key (known: name, level, shuffle)")
    name = d.get("name", "blosc-zstd")
    if name not in COMPRESSORS:
        raise ConfigError(f"{key}.name", f"must be one of {COMPRESSORS}, got {name!r}")
    shuffle = d.get("shuffle", "shuffle")
    if shuffle not in SHUFFLES:
        raise ConfigError(f"{key}.shuffle", f"must be one of {SHUFFLES}, got {shuffle!r}")
    level = d.get("level", 3)
    if isinstance(level, bool) or not isinstance(level, int) or not 0 <= level <= 22:
        raise ConfigError(f"{key}.level", f"must be an integer in 0..22, got {level!r}")
    if name.startswith("blosc") and level > 9:
        raise ConfigError(f"{key}.level", f"blosc levels are 0..9, got {level}")
    return Codec(compressor=name, level=level, shuffle=shuffle)
