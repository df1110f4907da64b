"""The run's finished-trajectory counts that budget.trajectories is measured against (no Ray)."""

import json

import pytest

from macarons_config.errors import ConfigError
from macarons_launch.recorder import RUN_STATE, finished_trajectories, remaining_trajectories, write_run_state


def test_state_file_round_trip_and_remaining_budget(tmp_path):
    assert finished_trajectories(tmp_path) == {}
    write_run_state(tmp_path, {1: 3, 0: 2})
    assert finished_trajectories(tmp_path) == {0: 2, 1: 3}
    assert not list(tmp_path.glob(".*.tmp"))                # the temporary was renamed, not left
    # 3 explorers now (one added on resume), 3 trajectories each.
    assert remaining_trajectories(3, 3, {0: 2, 1: 3}) == {0: 1, 1: 0, 2: 3}
    assert remaining_trajectories(1, 2, {0: 4}) == {0: 0, 1: 1}          # never negative
    assert remaining_trajectories(None, 2, {0: 4}) == {0: None, 1: None}  # no trajectories budget


def test_runs_without_a_state_file_count_their_trajectories_csv(tmp_path):
    (tmp_path / "metrics").mkdir()
    (tmp_path / "metrics" / "trajectories.csv").write_text(
        "explorer,trajectory,scene\n0,0,castle_0\n1,0,temple_0\n0,1,castle_0\n")
    assert finished_trajectories(tmp_path) == {0: 2, 1: 1}


@pytest.mark.parametrize("text", ["{not json", json.dumps({"format": "other/1", "finished_trajectories": {}}),
                                  json.dumps({"format": "macarons-run-state/1"})])
def test_a_damaged_state_file_is_a_clear_error_and_stays_as_it_was(tmp_path, text):
    (tmp_path / RUN_STATE).write_text(text)
    with pytest.raises(ConfigError) as error:
        finished_trajectories(tmp_path)
    assert RUN_STATE in str(error.value) and error.value.key == "resume"
    assert (tmp_path / RUN_STATE).read_text() == text
