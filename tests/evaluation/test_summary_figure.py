"""The run's summary figure: mean coverage per policy over every scene, with a band over
starts (evaluation.reports.summary_curves / plot_summary), and one average row in results.md."""

import numpy as np
import pytest

from evaluation.reports import markdown_table, plot_summary, summarise, summary_curves
from evaluation.runner import Trajectory


def _trajectory(scene, policy, start, coverage):
    coverage = np.asarray(coverage, dtype=np.float64)
    n = len(coverage)
    return Trajectory(scene_name=scene, policy=policy, start_number=start, start_pose=start, seed=0,
                      frame_world_T_cam=np.tile(np.eye(4), (n, 1, 1)), frame_is_pose=np.ones(n, bool),
                      frame_step=np.arange(n), pose_indices=np.arange(n), coverage=coverage,
                      auc=float(coverage.mean()), seconds=0.0)


@pytest.fixture
def trajectories():
    rng = np.random.default_rng(0)
    out = []
    for scene in ("a", "b", "c"):
        for policy in ("random", "oracle"):
            for start in range(4):
                out.append(_trajectory(scene, policy, start, np.sort(rng.random(6))))
    return out


def test_summary_curves_average_scenes_per_start_then_spread_over_starts(trajectories):
    curves = summary_curves(trajectories, ["random", "oracle", "volumetric"])
    assert set(curves) == {"random", "oracle"}                   # a policy that never flew has none
    for policy in ("random", "oracle"):
        # By hand: (starts, steps) of scene means, then mean and population std over starts.
        table = np.array([[t.coverage for t in trajectories if t.policy == policy and t.start_number == k]
                          for k in range(4)]).mean(axis=1)
        np.testing.assert_allclose(curves[policy]["mean"], table.mean(axis=0))
        np.testing.assert_allclose(curves[policy]["std"], table.std(axis=0))
        assert curves[policy]["starts"] == 4 and curves[policy]["scenes"] == 3
        # Its AUC is the mean over every trajectory of the policy (equal weights).
        assert curves[policy]["mean"].mean() == pytest.approx(
            np.mean([t.auc for t in trajectories if t.policy == policy]))


def test_the_summary_figure_is_written_and_results_md_has_one_average_row(trajectories, tmp_path):
    path = tmp_path / "coverage_summary.png"
    plot_summary(path, trajectories, ["random", "oracle"])
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = markdown_table(summarise(trajectories, ["random", "oracle"]), ["random", "oracle"])
    assert table.count("average") == 1
    # header, rule, scenes, average
    assert len([line for line in table.splitlines() if line.startswith("| ")]) == 2 + 3 + 1
