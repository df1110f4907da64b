"""The one reader of trajectory files: what the reports write reads back, anything else is refused
naming the file and what is wrong."""

import json

import pytest

from evaluation.trajectory_file import TRAJECTORY_FORMAT, TrajectoryFileError, read_trajectory


def test_a_trajectory_file_reads_back(tmp_path):
    path = tmp_path / "t.json"
    record = {"format": TRAJECTORY_FORMAT, "coverage": [0.0, 0.25]}
    path.write_text(json.dumps(record))
    assert read_trajectory(path) == record


@pytest.mark.parametrize("text, problem", [
    (None, "not a readable trajectory file"),
    ("{not json", "not a readable trajectory file"),
    (json.dumps({"format": "macarons-trajectory/0"}), "format is 'macarons-trajectory/0'"),
    (json.dumps([1, 2]), "format is 'list'"),
])
def test_anything_else_is_refused_naming_the_file(tmp_path, text, problem):
    path = tmp_path / "t.json"
    if text is not None:
        path.write_text(text)
    with pytest.raises(TrajectoryFileError) as error:
        read_trajectory(path)
    assert str(path) in str(error.value) and problem in str(error.value)
