"""`python launch.py task=evaluate` end to end (tiny preset, one procedural scene)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evaluation.recompute import recompute_coverage
from evaluation.trajectory_file import read_trajectory
from evaluation.reports import without_timings

ROOT = Path(__file__).resolve().parents[2]
SCENE = "scene.procedural=[{family:castle,seed:0}]"


def launch(*overrides, timeout=300):
    return subprocess.run([sys.executable, "launch.py", "preset=tiny", "task=evaluate", *overrides],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("evaluate")
    done = launch(SCENE, f"run_dir={run_dir}")
    assert done.returncode == 0, done.stderr[-3000:]
    return run_dir


def test_writes_results_table_curves_and_trajectories(run):
    results = json.loads((run / "results.json").read_text())
    per_policy = results["scenes"]["castle_0"]
    assert set(per_policy) == {"random", "volumetric", "oracle"}
    for entry in per_policy.values():
        assert len(entry["auc_per_start"]) == 2  # tiny: n_starts 2
        assert entry["auc_mean"] == pytest.approx(np.mean(entry["auc_per_start"]))
        assert len(entry["mean_curve"]) == 8 + 1  # tiny: 8 steps
    # every policy flew from the same starts
    starts = {name: tuple(entry["start_poses"]) for name, entry in per_policy.items()}
    assert len(set(starts.values())) == 1
    # on a procedural scene the greedy oracle beats the random walk
    assert per_policy["oracle"]["auc_mean"] > per_policy["random"]["auc_mean"]
    table = (run / "results.md").read_text()
    assert "| castle_0 |" in table and "+-" in table and "| **average** |" in table
    assert (run / "coverage_castle_0.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    files = sorted((run / "trajectories").glob("*.json"))
    assert len(files) == 3 * 2


def test_trajectory_file_is_complete_and_consistent(run):
    record = read_trajectory(run / "trajectories" / "castle_0__random__start00.json")
    assert record["image"]["height"] == 36 and record["image"]["width"] == 64
    assert record["image"]["fov_deg"] == 60.0
    assert "OpenCV" in record["camera_convention"]
    assert record["scene"]["source"].startswith("procedural")
    frames = record["frames"]
    assert len(frames) == 1 + 8 * 2  # start + steps x frames_per_step
    kinds = [frame["kind"] for frame in frames]
    assert kinds == ["pose"] + ["interpolated", "pose"] * 8
    pose_frames = [frame for frame in frames if frame["kind"] == "pose"]
    assert [f["coverage"] for f in pose_frames] == record["coverage"]
    assert [f["pose_index"] for f in pose_frames] == record["pose_indices"]
    assert record["auc"] == pytest.approx(np.mean(record["coverage"]))
    assert np.asarray(frames[0]["world_T_cam"]).shape == (4, 4)


def test_independent_recompute_matches_the_recorded_coverage(run):
    for name in ("castle_0__random__start00.json", "castle_0__oracle__start01.json"):
        record = read_trajectory(run / "trajectories" / name)
        recomputed = recompute_coverage(record, n_points=4000)
        assert np.max(np.abs(recomputed - np.asarray(record["coverage"]))) < 0.04


def test_bad_config_exits_before_work_naming_the_key(tmp_path):
    done = launch(SCENE, "policy=[random,greedy]", f"run_dir={tmp_path / 'x'}")
    assert done.returncode == 2
    assert "config key 'policy'" in done.stderr and "greedy" in done.stderr
    assert not (tmp_path / "x").exists()
    done = launch("scene=files", "scene.files=[/no/such/mesh.obj]", f"run_dir={tmp_path / 'y'}")
    assert done.returncode == 2
    assert "/no/such/mesh.obj" in done.stderr and "scene.files" in done.stderr


def test_backprojection_variant_end_to_end_and_recomputed(tmp_path):
    done = launch(SCENE, "policy=random", "evaluation.variant=backprojection",
                  "evaluation.steps=4", f"run_dir={tmp_path}")
    assert done.returncode == 0, done.stderr[-3000:]
    record = read_trajectory(tmp_path / "trajectories" / "castle_0__random__start00.json")
    assert record["coverage_protocol"]["variant"] == "backprojection"
    assert len(record["coverage"]) == 5
    recomputed = recompute_coverage(record, n_points=4000)
    assert np.max(np.abs(recomputed - np.asarray(record["coverage"]))) < 0.04


def test_two_workers_give_the_results_and_files_of_one(tmp_path):
    """task=evaluate workers=2 spreads the trajectories over two Ray actors; results.json and
    every trajectory file equal those of workers=1 but for timings."""
    scenes = "scene.procedural=[{family:castle,seed:0},{family:temple,seed:0}]"
    policies = "policy=[random,volumetric,macarons_perfect_depth_untrained]"
    runs = {}
    for workers in (1, 2):
        runs[workers] = tmp_path / f"w{workers}"
        done = launch(scenes, policies, f"workers={workers}", "evaluation.diagnostics_every=4",
                      f"run_dir={runs[workers]}", timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        if workers == 2:
            assert "evaluation over 2 Ray actors" in done.stdout
            # Not a terminal: a plain line per finished trajectory (2 scenes x 2 starts x 3 policies).
            assert done.stdout.count("] trajectory ") == 12
    one, two = (json.loads((runs[w] / "results.json").read_text()) for w in (1, 2))
    assert without_timings(one["scenes"]) == without_timings(two["scenes"])
    assert without_timings(one["trajectories"]) == without_timings(two["trajectories"])
    files = sorted(p.name for p in (runs[1] / "trajectories").glob("*.json"))
    assert len(files) == 12 and files == sorted(p.name for p in (runs[2] / "trajectories").glob("*.json"))
    for name in files:
        a, b = (json.loads((runs[w] / "trajectories" / name).read_text()) for w in (1, 2))
        assert without_timings(a) == without_timings(b), name
    assert (runs[2] / "coverage_summary.png").is_file() and (runs[2] / "logs" / "ray.log").is_file()
