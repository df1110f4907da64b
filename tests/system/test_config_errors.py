"""Bad configuration stops the run with a clear error before Ray starts."""

import subprocess
import sys

import pytest

from macarons_launch.tasks import EXIT_BAD_CONFIG, dispatch

from system_config import ROOT, compose_config


@pytest.mark.parametrize("override, key", [("workers=0", "workers"), ("replay.depth=-1", "replay.depth"),
                                            ("learner.lr.coverage=-1", "learner.lr.coverage"),
                                            ("budget.minutes=0", "budget.minutes"),
                                            ("ray.explorer_threads=0", "ray.explorer_threads"),
                                            ("evaluation.diagnostics_every=-1", "evaluation.diagnostics_every")])
def test_bad_values_exit_before_ray(tmp_path, capsys, override, key):
    import ray

    cfg = compose_config("preset=tiny", f"run_dir={tmp_path}", override)
    assert dispatch(cfg) == EXIT_BAD_CONFIG
    assert f"'{key}'" in capsys.readouterr().err
    assert not ray.is_initialized()
    assert not (tmp_path / "memory.zarr").exists()


def test_replay_task_needs_a_memory(tmp_path, capsys):
    cfg = compose_config("preset=tiny", "task=replay", f"run_dir={tmp_path}")
    assert dispatch(cfg) == EXIT_BAD_CONFIG
    assert "memory.url" in capsys.readouterr().err


def test_unknown_scene_is_refused_by_the_command_line(tmp_path):
    run = subprocess.run([sys.executable, "launch.py", "preset=tiny", "scene=atlantis", f"run_dir={tmp_path}"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode != 0
    assert "scene/atlantis" in run.stderr
    assert not (tmp_path / "memory.zarr").exists()


def test_a_damaged_checkpoint_is_refused_before_ray(tmp_path, capsys):
    import ray

    first = compose_config("preset=tiny", f"run_dir={tmp_path}", "workers=1")
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "latest.pt").write_bytes(b"garbage")
    assert dispatch(first) == EXIT_BAD_CONFIG
    assert "latest.pt" in capsys.readouterr().err
    assert not ray.is_initialized()
    assert (tmp_path / "checkpoints" / "latest.pt").read_bytes() == b"garbage"     # left as it was
