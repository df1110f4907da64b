"""benchmarks/online_adaptation.py: the online run is the RGB track started from the weights,
on the one scene, and the curves it reports are the means of what it scored."""

import importlib.util
import shlex
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("online_adaptation", ROOT / "benchmarks" / "online_adaptation.py")
online = importlib.util.module_from_spec(spec)
sys.modules["online_adaptation"] = online
spec.loader.exec_module(online)


def test_the_dry_run_learns_on_the_rgb_track_from_the_weights_on_that_scene_only(tmp_path, capsys):
    weights = tmp_path / "w.pt"
    weights.write_bytes(b"not read by a dry run")
    assert online.main(["--weights", str(weights), "--procedural", "castle:11", "--minutes", "7",
                        "--out", str(tmp_path / "out"), "--dry-run"]) == 0
    evaluate, depth, learn = [shlex.split(line) for line in capsys.readouterr().out.splitlines()]
    scene = ["scene=procedural", "scene.procedural=[{family: castle, seed: 11}]"]
    assert all(a in evaluate for a in [*scene, "task=evaluate", "policy=[macarons]", f"evaluation.weights={weights}"])
    assert depth[depth.index("--procedural") + 1] == "castle:11" and depth[depth.index("--weights") + 1] == str(weights)
    assert all(a in learn for a in [*scene, "track=rgb", f"learner.initial_weights={weights}", "budget.minutes=7"])
    assert "task=evaluate" not in learn and not any(a.startswith("track=perfect") for a in learn)


def test_bad_scene_entries_are_refused_naming_them(tmp_path):
    with pytest.raises(SystemExit, match="castle11"):
        online.trials([], ["castle11"])
    with pytest.raises(SystemExit, match="nope.glb"):
        online.trials([str(tmp_path / "nope.glb")], [])


def test_the_mean_curve_and_the_gain_are_computed_over_the_scenes():
    curves = {"a": [{"minutes": 0.0, "auc": 0.5, "abs_rel": 0.4, "delta1": 0.3},
                    {"minutes": 10.0, "auc": 0.6, "abs_rel": 0.2, "delta1": 0.5}],
              "b": [{"minutes": 0.0, "auc": 0.7, "abs_rel": 0.6, "delta1": 0.1},
                    {"minutes": 5.0, "auc": 0.0, "abs_rel": 0.0, "delta1": 0.0},
                    {"minutes": 10.0, "auc": 0.8, "abs_rel": 0.4, "delta1": 0.4}]}
    mean = online.mean_curve(curves)
    assert [p["minutes"] for p in mean] == [0.0, 10.0]        # minute 5: only one scene has it
    assert mean[1]["auc"] == pytest.approx(0.7) and mean[1]["delta1"] == pytest.approx(0.45)
    gain = online.gains(mean)
    assert gain["auc"] == pytest.approx(0.1) and gain["delta1"] == pytest.approx(0.25)
    assert gain["abs_rel"] == pytest.approx(-0.2)
