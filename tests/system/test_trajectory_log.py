"""The per-trajectory log of a training run and its learning diagnostics (no Ray):
metrics/trajectories.csv columns and their upgrade on resume, the summary's means of each
explorer's last trajectory, the live display's columns."""

import csv

import pytest

from macarons_config.errors import ConfigError
from evaluation.learning_diagnostics import DIAGNOSTIC_KEYS
from macarons_launch.display import DIAGNOSTIC_COLUMNS, explorer_table
from macarons_launch.recorder import TRAJECTORY_FIELDS, last_diagnostics, trajectory_rows, upgrade_trajectory_csv


def test_the_csv_closes_with_the_diagnostics_and_reads_them_back_as_numbers(tmp_path):
    assert TRAJECTORY_FIELDS[-len(DIAGNOSTIC_KEYS):] == DIAGNOSTIC_KEYS
    (tmp_path / "metrics").mkdir()
    path = tmp_path / "metrics" / "trajectories.csv"
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, TRAJECTORY_FIELDS)
        writer.writeheader()
        writer.writerow({"explorer": 0, "trajectory": 0, "auc": 0.5, "depth_abs_rel": 0.25, "gain_spearman": None})
    (row,) = trajectory_rows(tmp_path)
    assert row["depth_abs_rel"] == 0.25 and row["gain_spearman"] is None and row["auc"] == 0.5


def test_an_older_csv_is_upgraded_in_place_and_keeps_its_rows(tmp_path):
    path = tmp_path / "trajectories.csv"
    path.write_text("explorer,trajectory,scene,auc\n0,0,castle_0,0.4\n1,0,temple_0,\n")
    upgrade_trajectory_csv(path)
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == TRAJECTORY_FIELDS
    assert [(r["explorer"], r["scene"], r["auc"], r["depth_abs_rel"]) for r in rows] == [
        ("0", "castle_0", "0.4", ""), ("1", "temple_0", "", "")]
    assert not list(tmp_path.glob(".*.tmp"))
    before = path.read_text()
    upgrade_trajectory_csv(path)                      # already current: left as it is
    assert path.read_text() == before
    path.write_text("explorer,trajectory,colour\n0,0,red\n")
    with pytest.raises(ConfigError, match="colour"):
        upgrade_trajectory_csv(path)


def test_the_summary_averages_each_explorers_last_diagnosed_trajectory():
    def row(explorer, trajectory, depth, spearman=None):
        return {"explorer": explorer, "trajectory": trajectory, "depth_abs_rel": depth, "depth_delta1": None,
                "occupancy_auroc": None, "occupancy_accuracy": None, "gain_spearman": spearman}

    rows = [row(0, 1, 0.5, 0.2), row(0, 0, 0.9, 0.9), row(1, 0, 0.1), row(1, 1, None)]
    means = last_diagnostics(rows)
    assert means["depth_abs_rel"] == pytest.approx((0.5 + 0.1) / 2)   # (1, 1) measured nothing
    assert means["gain_spearman"] == pytest.approx(0.2)
    assert means["depth_delta1"] is None
    assert last_diagnostics([{"explorer": 0, "trajectory": 0, "auc": 0.3}]) is None


def test_the_display_shows_the_running_diagnostics_per_explorer():
    from rich.console import Console

    progress = {0: {"scene": "castle_0", "trajectory": 2, "step": 7, "steps_per_s": 1.0, "version": 3,
                    "wait_s": 0, "finished": 2, "diagnostics": {"depth_abs_rel": 0.4567, "gain_spearman": None}},
                1: {"scene": "temple_0", "trajectory": 0, "step": 0, "diagnostics": None}}
    table = explorer_table(progress)
    assert [c.header for c in table.columns][-len(DIAGNOSTIC_COLUMNS):] == list(DIAGNOSTIC_COLUMNS)
    console = Console(width=200, record=True)
    console.print(table)
    text = console.export_text()
    assert "0.457" in text and text.count("castle_0") == 1


def test_the_display_shows_step_of_steps_and_each_explorers_eta():
    from rich.console import Console

    from macarons_launch.display import Pace

    progress = {0: {"scene": "castle_0", "trajectory": 2, "step": 40, "steps_per_s": 0.5, "version": 3,
                    "wait_s": 0, "finished": 2}}
    table = explorer_table(progress, Pace(progress, 100, {0: 2}, 95.0, None))
    console = Console(width=200, record=True)
    console.print(table)
    text = console.export_text()
    assert "40/100" in text and "5:20" in text             # 160 steps at 0.5 steps/s
