"""The `memory:` preset sections build a MemoryConfig; bad values name their key."""

from pathlib import Path

import pytest
import yaml

from macarons_config.errors import ConfigError
from memory_store import Codec, MemoryConfig

PRESETS = Path(__file__).resolve().parents[2] / "conf" / "preset"


@pytest.mark.parametrize("preset, slots", [("tiny", 2), ("cpu", 5), ("paper", 10)])
def test_presets_build(preset, slots):
    section = yaml.safe_load((PRESETS / f"{preset}.yaml").read_text())["memory"]
    config = MemoryConfig.from_cfg({"memory": section})
    assert config.slots_per_explorer == slots
    assert config.codec == Codec(compressor="blosc-zstd", level=3, shuffle="shuffle")
    assert config.url is None and config.prefetch_depth == 2 and config.background_writer is True
    assert config.portable is False


def test_from_a_hydra_node_made_plain_by_the_launch_layer():
    from omegaconf import OmegaConf

    from macarons_launch.config import plain_config

    cfg = OmegaConf.create({"memory": {"slots_per_explorer": 3, "compressor": {"name": "zstd", "level": 9}}})
    config = MemoryConfig.from_cfg(plain_config(cfg))
    assert config.slots_per_explorer == 3 and config.codec.compressor == "zstd" and config.codec.level == 9


@pytest.mark.parametrize("section, key", [
    ({"slots_per_explorer": 0}, "memory.slots_per_explorer"),
    ({"slots_per_explorer": "10"}, "memory.slots_per_explorer"),
    ({"prefetch_depth": -1}, "memory.prefetch_depth"),
    ({"batch_timeout_s": 0}, "memory.batch_timeout_s"),
    ({"compressor": {"name": "lzma"}}, "memory.compressor.name"),
    ({"compressor": {"name": "blosc-zstd", "level": 12}}, "memory.compressor.level"),
    ({"compressor": {"shuffle": "twice"}}, "memory.compressor.shuffle"),
    ({"compressor": {"nme": "zstd"}}, "memory.compressor.nme"),
    ({"slots": 3}, "memory.slots"),
    ({"portable": "yes"}, "memory.portable"),
    ({"url": ""}, "memory.url"),
    ({"background_writer": "yes"}, "memory.background_writer"),
])
def test_bad_values_name_the_key(section, key):
    with pytest.raises(ConfigError) as info:
        MemoryConfig.from_dict(section)
    assert info.value.key == key
