import math

import numpy as np
import pytest

from macarons_config.errors import ConfigError
from workers.margins import MarginConfig, carving_margin, schedule_fraction


@pytest.mark.parametrize("schedule", ["arctan", "linear", "constant"])
def test_margins_are_monotone_and_bounded(schedule):
    config = MarginConfig(schedule=schedule, start_fraction=0.05, end_fraction=0.5)
    margins = np.array([carving_margin(config, step, 100, 20.0) for step in range(100)])
    assert np.all(np.diff(margins) >= -1e-12)
    assert margins.min() >= 0.05 * 20.0 - 1e-12
    assert margins.max() <= 0.5 * 20.0 + 1e-12


def test_arctan_schedule_matches_the_closed_form():
    config = MarginConfig(schedule="arctan", start_fraction=0.0, end_fraction=0.5)
    for step in (0, 13, 49, 50, 77, 99):
        u = step / 99
        expected = (math.atan(10 * (u - 0.5)) + math.atan(5)) / (2 * math.atan(5))
        assert schedule_fraction(config, step, 100) == pytest.approx(expected)
    assert carving_margin(config, 0, 100, 8.0) == pytest.approx(0.0)
    assert carving_margin(config, 99, 100, 8.0) == pytest.approx(4.0)
    # The arctan grows slowly at first, unlike the linear schedule.
    linear = MarginConfig(schedule="linear", end_fraction=0.5)
    assert carving_margin(config, 20, 100, 8.0) < carving_margin(linear, 20, 100, 8.0)


def test_margin_scales_with_the_box_not_the_units():
    config = MarginConfig()
    assert carving_margin(config, 30, 100, 1000.0) == pytest.approx(1000.0 * carving_margin(config, 30, 100, 1.0))


@pytest.mark.parametrize("values, key", [
    ({"start_fraction": -0.1}, "margin.start_fraction"),
    ({"end_fraction": -1.0}, "margin.end_fraction"),
    ({"start_fraction": 0.4, "end_fraction": 0.1}, "margin.end_fraction"),
    ({"schedule": "cubic"}, "margin.schedule"),
    ({"sharpness": 0.0}, "margin.sharpness"),
    ({"speed": 1.0}, "margin.speed"),
])
def test_invalid_margins_are_refused_naming_the_key(values, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        MarginConfig.from_dict(values)
