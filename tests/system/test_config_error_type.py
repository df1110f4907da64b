"""The shared config-validation helpers: absent sections, non-mappings and misspelt keys."""

import pytest
from omegaconf import OmegaConf

from macarons_config.errors import ConfigError
from macarons_config.readers import reject_unknown, section_mapping
from learner.config import AugmentationConfig
from scenes.config import CameraConfig


def test_section_mapping_accepts_dicts_and_omegaconf_and_names_the_key_otherwise():
    assert section_mapping(None, "learner") == {}
    assert section_mapping(OmegaConf.create({"a": 1}), "learner") == {"a": 1}
    with pytest.raises(ConfigError) as error:
        section_mapping([1, 2], "learner.batch")
    assert error.value.key == "learner.batch" and "mapping" in error.value.problem


def test_reject_unknown_names_the_first_misspelt_key_with_its_section():
    reject_unknown({"lr": 1}, ("lr", "batch"), "learner")
    with pytest.raises(ConfigError) as error:
        reject_unknown({"lr": 1, "zeta": 2, "btach": 3}, ("lr", "batch"), "learner")
    assert error.value.key == "learner.btach" and "batch, lr" in error.value.problem
    with pytest.raises(ConfigError) as error:
        reject_unknown({"x": 1}, (), "")
    assert error.value.key == "x"


@pytest.mark.parametrize("build, bad, key", [
    (AugmentationConfig.from_dict, {"rotation_probabilty": 0.5}, "learner.augmentation.rotation_probabilty"),
    (AugmentationConfig.from_dict, {"rotation_probability": 1.5}, "learner.augmentation.rotation_probability"),
    (CameraConfig.from_dict, {"heigth": 90}, "camera.heigth"),
])
def test_rooms_use_them(build, bad, key):
    with pytest.raises(ConfigError) as error:
        build(bad)
    assert error.value.key == key
