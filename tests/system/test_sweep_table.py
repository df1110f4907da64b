"""A sweep's table: a row per job folder, from its overrides.yaml and summary.json, best first
in results.md."""

import csv
import json

import yaml

from macarons_launch.sweep_table import write_sweep_table


def _job(root, name, overrides, summary):
    folder = root / name
    folder.mkdir()
    (folder / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    if summary is not None:
        (folder / "summary.json").write_text(json.dumps(summary))


def test_one_row_per_job_in_job_order_and_best_first_in_the_markdown(tmp_path):
    _job(tmp_path, "10_replay.depth=5", ["replay.depth=5"], {"objective": 0.61, "reason": "budget", "seconds": 90})
    _job(tmp_path, "2_replay.depth=1", ["replay.depth=1"], {"objective": 0.7, "reason": "budget", "seconds": 30})
    _job(tmp_path, "3_replay.depth=9", ["replay.depth=9"], None)                   # failed: no summary
    (tmp_path / ".hydra").mkdir()                                                   # not a job
    rows = write_sweep_table(tmp_path)
    assert [r["job"] for r in rows] == ["2_replay.depth=1", "3_replay.depth=9", "10_replay.depth=5"]
    with open(tmp_path / "results.csv") as handle:
        saved = list(csv.DictReader(handle))
    assert [(r["overrides"], r["objective"], r["minutes"]) for r in saved] == [
        ("replay.depth=1", "0.7", "0.5"), ("replay.depth=9", "", ""), ("replay.depth=5", "0.61", "1.5")]
    table = [line for line in (tmp_path / "results.md").read_text().splitlines() if line.startswith("| ")][2:]
    assert [line.split(" | ")[0] for line in table] == ["| 2_replay.depth=1", "| 10_replay.depth=5",
                                                       "| 3_replay.depth=9"]
    assert "| no summary |" in table[-1]
