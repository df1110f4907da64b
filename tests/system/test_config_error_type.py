"""The shared config readers (macarons_config/readers.py): absent sections, non-mappings, misspelt keys, and
one behaviour for every typed value (bool is no integer, NaN is no number), each error naming the full key."""

import pytest
from omegaconf import OmegaConf

from macarons_config.errors import ConfigError
from macarons_config.readers import (Section, boolean, choice, fraction, integer, integers, number, optional, positive,
                                     reject_unknown, section_mapping, sequence, text)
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


@pytest.mark.parametrize("read, value, problem", [
    (integer, True, "must be an integer, got True"),
    (integer, 3.0, "must be an integer, got 3.0"),
    (integer, "3", "must be an integer, got '3'"),
    (number, False, "must be a number, got False"),
    (number, "0.5", "must be a number, got '0.5'"),
    (number, float("nan"), "must be a finite number, got nan"),
    (number, float("inf"), "must be a finite number, got inf"),
    (boolean, 1, "must be true or false, got 1"),
    (boolean, "yes", "must be true or false, got 'yes'"),
    (text, "  ", "must be a non-empty string, got '  '"),
    (sequence, "abc", "expected a list, got 'abc'"),
    (sequence, {"a": 1}, "expected a list, got {'a': 1}"),
    (integers, [1, 2.0], "must be a list of integers, got [1, 2.0]"),
])
def test_readers_refuse_the_wrong_type_naming_the_full_key(read, value, problem):
    with pytest.raises(ConfigError) as error:
        read(value, "learner.lr.coverage")
    assert error.value.key == "learner.lr.coverage" and error.value.problem == problem


def test_readers_check_bounds_and_return_typed_values():
    import numpy as np

    assert integer(np.int64(4), "k", minimum=4) == 4 and type(integer(np.int64(4), "k")) is int
    assert number(2, "k") == 2.0 and type(number(2, "k")) is float
    assert fraction(0, "k") == 0.0 and fraction(1, "k", allow_zero=False) == 1.0
    cases = [(lambda: integer(0, "k", minimum=1), "must be >= 1, got 0"),
             (lambda: integer(9, "k", maximum=8), "must be <= 8, got 9"),
             (lambda: number(0.0, "k", low=0.0, low_open=True), "must be > 0.0, got 0.0"),
             (lambda: number(1.0, "k", high=1.0, high_open=True), "must be < 1.0, got 1.0"),
             (lambda: positive(-1, "k"), "must be > 0, got -1.0"),
             (lambda: fraction(0, "k", allow_zero=False), "must be > 0, got 0.0"),
             (lambda: fraction(1.5, "k"), "must be <= 1, got 1.5"),
             (lambda: choice("w", "k", ("x", "y")), "must be one of x, y, got 'w'")]
    for call, problem in cases:
        with pytest.raises(ConfigError) as error:
            call()
        assert error.value.problem == problem
    assert optional(integer, None, "k") is None and optional(integer, 3, "k", minimum=1) == 3


def test_a_section_names_its_keys_refuses_unknown_ones_and_missing_required_ones():
    section = Section({"steps": 3, "inner": {"x": 1}}, "explorer", ("steps", "inner", "seed"))
    assert section.integer("steps", 100, minimum=1) == 3 and section.integer("seed", 7) == 7
    assert section.section("inner").integer("x") == 1 and section.optional(integer, "seed") is None
    with pytest.raises(ConfigError) as error:
        section.integer("seed")
    assert (error.value.key, error.value.problem) == ("explorer.seed", "is missing")
    with pytest.raises(ConfigError) as error:
        section.section("inner", ("y",))
    assert error.value.key == "explorer.inner.x"
    with pytest.raises(ConfigError) as error:
        Section({"stpes": 3}, "explorer", ("steps",))
    assert error.value.key == "explorer.stpes"
    assert Section({"workers": 2}, "").integer("workers") == 2
