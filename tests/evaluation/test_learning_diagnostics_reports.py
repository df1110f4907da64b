"""The learned planners' learning diagnostics in results.json, results.md and the trajectory
files: means over starts then scenes, computed here by hand; baselines carry none."""

import json

import numpy as np
import pytest

from evaluation.learning_diagnostics import DIAGNOSTIC_KEYS, LEARNING_KEYS
from evaluation.reports import _json_ready, diagnostics_table, results_line, summarise, write_reports
from evaluation.runner import Trajectory
from tests.evaluation.scenes_for_tests import small_config


def trajectory(scene, policy, start, auc, diagnostics=None):
    coverage = np.full(3, auc)
    return Trajectory(scene_name=scene, policy=policy, start_number=start, start_pose=start, seed=0,
                      frame_world_T_cam=np.repeat(np.eye(4)[None], 3, axis=0), frame_is_pose=np.ones(3, bool),
                      frame_step=np.arange(3), pose_indices=np.arange(3), coverage=coverage, auc=auc,
                      seconds=1.0, diagnostics=diagnostics)


def values(depth, spearman):
    return {"depth_abs_rel": depth, "depth_delta1": 1 - depth, "occupancy_auroc": 0.6,
            "occupancy_accuracy": 0.8, "gain_spearman": spearman, "decisions": [], "depth_frames": 3}


def test_results_average_the_diagnostics_over_starts_then_scenes():
    runs = [trajectory("a", "random", 0, 0.3), trajectory("a", "macarons", 0, 0.4, values(0.2, 0.5)),
            trajectory("a", "macarons", 1, 0.5, values(0.4, None)),
            trajectory("b", "macarons", 0, 0.6, values(0.6, 0.1))]
    summary = json.loads(json.dumps(_json_ready(summarise(runs, ["random", "macarons"]))))
    per_scene = summary["scenes"]["a"]["macarons"]["diagnostics"]
    assert per_scene["depth_abs_rel"] == pytest.approx(0.3)
    assert per_scene["gain_spearman"] == pytest.approx(0.5)          # the start that measured it
    assert "diagnostics" not in summary["scenes"]["a"]["random"]
    average = summary["average"]["macarons"]["diagnostics"]
    assert average["depth_abs_rel"] == pytest.approx((0.3 + 0.6) / 2)
    assert average["gain_spearman"] == pytest.approx((0.5 + 0.1) / 2)
    assert set(average) == set(DIAGNOSTIC_KEYS)
    assert "diagnostics" not in summary["average"]["random"]
    lines = {(t.policy, t.start_number, t.scene_name): results_line(t) for t in runs}
    assert lines[("macarons", 1, "a")]["gain_spearman"] is None
    assert lines[("macarons", 0, "b")]["depth_abs_rel"] == 0.6
    assert "depth_abs_rel" not in lines[("random", 0, "a")]
    table = diagnostics_table(summary, ["random", "macarons"])
    assert table.splitlines()[0] == "| policy | " + " | ".join(LEARNING_KEYS) + " |"
    assert table.splitlines()[2] == "| macarons | 0.450 | 0.550 | 0.600 | 0.800 | 0.300 |"
    assert len(table.splitlines()) == 3                 # no row for the baseline


def test_no_diagnostics_table_without_a_learned_planner(tmp_path):
    config = small_config(policy=["random"], steps=2)
    paths = write_reports(tmp_path, [trajectory("a", "random", 0, 0.3)], config, {})
    assert "Learning diagnostics" not in paths["table"].read_text()
    assert "diagnostics" not in json.loads(paths["results"].read_text())["average"]["random"]
