"""Bad input fails before anything heavy starts, with exit status 2 (3 for an unreadable mesh)
and a short message naming the key or file: unknown keys (Hydra's own refusal would exit 1),
a garbage weights file, a mesh that is not one in task=train (before Ray, nothing left)."""

import subprocess
import sys

import pytest

from macarons_launch.tasks import EXIT_BAD_CONFIG, EXIT_BAD_INPUT, dispatch

from system_config import ROOT, compose_config


def launch(*args, timeout=300):
    return subprocess.run([sys.executable, "launch.py", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_unknown_keys_and_options_exit_2_like_other_config_errors(tmp_path):
    done = launch("preset=tiny", "explorer.stepz=3", f"run_dir={tmp_path / 'a'}")
    assert done.returncode == EXIT_BAD_CONFIG, done.stderr[-2000:]
    assert "invalid configuration" in done.stderr and "explorer.stepz" in done.stderr
    # In a sweep: every value of the swept keys is composed before the first job starts.
    done = launch("-m", "preset=tiny", "scene=procedural,atlantis", f"hydra.sweep.dir={tmp_path / 'b'}")
    assert done.returncode == EXIT_BAD_CONFIG and "scene/atlantis" in done.stderr
    done = launch("-m", "preset=tiny", "replay.depth=1,2", "learner.lrr=1", f"hydra.sweep.dir={tmp_path / 'c'}")
    assert done.returncode == EXIT_BAD_CONFIG and "learner.lrr" in done.stderr
    assert not any((tmp_path / name).exists() for name in "abc")


def _cut_torch_file(path):
    import io

    import torch

    buffer = io.BytesIO()
    torch.save({"depth": {"w": torch.zeros(100)}}, buffer)
    path.write_bytes(buffer.getvalue()[:300])


@pytest.mark.parametrize("content, reason", [(b"garbage\n", "not a torch file"),
                                             (b"", "empty or cut short"),
                                             (_cut_torch_file, "zip archive")])
def test_garbage_weights_stop_an_evaluation_with_one_line(tmp_path, capsys, content, reason):
    garbage = tmp_path / "garbage.pt"
    content(garbage) if callable(content) else garbage.write_bytes(content)
    cfg = compose_config("preset=tiny", "task=evaluate", "policy=[macarons]", f"evaluation.weights={garbage}",
                         f"run_dir={tmp_path / 'run'}")
    assert dispatch(cfg) == EXIT_BAD_CONFIG
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and str(garbage) in lines[0] and "evaluation.weights" in lines[0], lines
    assert reason in lines[0] and "weights_only=False" not in lines[0]
    assert not (tmp_path / "run").exists()


def test_a_mesh_that_is_not_one_stops_a_training_run_before_ray(tmp_path):
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\nv 1 2\n")
    run_dir = tmp_path / "runs" / "new"
    done = launch("preset=tiny", "scene=files", f"scene.files=[{bad}]", "train.progress=false",
                  f"run_dir={run_dir}", timeout=240)
    assert done.returncode == EXIT_BAD_INPUT, (done.stdout[-2000:], done.stderr[-2000:])
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "no triangle faces" in lines[0], done.stderr
    assert "Started a local Ray" not in done.stdout + done.stderr
    assert not (tmp_path / "runs").exists()            # no memory, no checkpoint, no folder
