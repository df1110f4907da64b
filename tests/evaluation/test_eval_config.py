import pytest

from macarons_config.errors import ConfigError
from evaluation.config import EvaluationConfig, parse_policies

SECTION = dict(n_points=2000, steps=8, n_starts=2, frames_per_step=2, sensor_range=1.0,
               depth_tolerance=0.005, cover_distance=0.03, voxel_cells=16, ray_stride=4)


def build(policy="random", seed=0, **changes):
    section = {**SECTION, **changes}
    return EvaluationConfig.from_dict(section, policy=policy, seed=seed)


def test_valid_section_builds_typed_config():
    config = build(policy=["oracle", "random"], variant="backprojection", seed=4)
    assert config.policies == ("oracle", "random")
    assert config.coverage.variant == "backprojection"
    assert config.coverage.n_points == 2000 and config.steps == 8 and config.seed == 4
    assert config.volumetric.cells == 16 and config.coverage.pixel_slack == 1.0
    assert config.as_dict()["coverage"]["sensor_range"] == 1.0


def test_policy_accepts_a_name_a_comma_string_or_a_list():
    assert parse_policies("random") == ("random",)
    assert parse_policies("random, oracle") == ("random", "oracle")
    assert parse_policies(["volumetric"]) == ("volumetric",)


@pytest.mark.parametrize("policy, message", [
    ("greedy", "unknown policy 'greedy'"),
    ([], "names no policy"),
    (["random", "random"], "twice"),
    (None, "is missing"),
    (3, "must be a name or a list"),
])
def test_bad_policy_names_the_policy_key(policy, message):
    with pytest.raises(ConfigError, match=message) as error:
        build(policy=policy)
    assert error.value.key == "policy"


@pytest.mark.parametrize("key, value, message", [
    ("steps", 0, "must be >= 1"),
    ("n_points", 2.5, "must be an integer"),
    ("sensor_range", 0.0, "must be > 0.0"),
    ("cover_distance", "far", "must be a number"),
    ("voxel_cells", 1000, "must be <= 512"),
    ("variant", "exact", "must be one of"),
    ("progress", "yes", "true or false"),
    ("frames_per_step", True, "must be an integer"),
    ("sensor_rnage", 1.0, "unknown key"),
    ("diagnostics_every", -1, "must be >= 0"),
    ("diagnostics_every", 2.5, "must be an integer"),
    ("diagnostics_every", "often", "must be an integer"),
])
def test_bad_values_name_their_key(key, value, message):
    with pytest.raises(ConfigError, match=message) as error:
        build(**{key: value})
    assert error.value.key == f"evaluation.{key}"


def test_missing_key_is_named():
    section = dict(SECTION)
    del section["steps"]
    with pytest.raises(ConfigError, match="is missing") as error:
        EvaluationConfig.from_dict(section, policy="random")
    assert error.value.key == "evaluation.steps"


def test_from_cfg_reads_the_section_and_the_top_level_keys():
    config = EvaluationConfig.from_cfg({"evaluation": SECTION, "policy": ["oracle"], "seed": 3})
    assert config.policies == ("oracle",) and config.seed == 3
    with pytest.raises(ConfigError) as error:
        EvaluationConfig.from_cfg({"policy": "random"})
    assert error.value.key == "evaluation"


def test_diagnostics_cadence_defaults_and_turns_off_at_zero():
    assert build().diagnostics_every == 10
    config = build(diagnostics_every=3)
    assert config.diagnostics.every == 3 and config.diagnostics.coverage == config.coverage
    assert config.as_dict()["diagnostics_every"] == 3
    assert build(diagnostics_every=0).diagnostics is None
