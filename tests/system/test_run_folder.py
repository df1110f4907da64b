"""A launch is accepted or refused before it writes anything into a run folder: a new launch
into a folder holding another run, a resume that changes a key it may not change, an
evaluation into a training run, a checkpoint that would run code. A refused launch leaves the
folder byte for byte as it was; a resume may change only workers, budget, ray, train, fault."""

import json
import subprocess
import sys

import torch
from omegaconf import OmegaConf

from macarons_launch.tasks import EXIT_BAD_CONFIG, dispatch
from macarons_launch.run_folder import OVERRIDES, task_of
from learner.checkpoint import FORMAT

from system_config import ROOT, compose_config, make_run, run_command, snapshot


def launch(*args):
    return subprocess.run([sys.executable, "launch.py", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def test_a_new_launch_into_a_folder_holding_another_run_is_refused_and_writes_nothing(tmp_path):
    run = make_run(tmp_path / "run")
    before = snapshot(run)
    done = launch(f"run_dir={run}", "preset=cpu")
    assert done.returncode == EXIT_BAD_CONFIG, done.stderr[-2000:]
    assert "config key 'run_dir'" in done.stderr and "camera.height (run 36, this command 90)" in done.stderr
    assert f"resume={run}" in done.stderr
    assert snapshot(run) == before


def test_a_resume_that_changes_other_keys_is_refused_naming_them(tmp_path):
    run = make_run(tmp_path / "run")
    before = snapshot(run)
    done = launch(f"resume={run}", "preset=cpu", "budget.trajectories=1")
    assert done.returncode == EXIT_BAD_CONFIG, done.stderr[-2000:]
    assert "config key 'resume'" in done.stderr and "camera.height (run 36, this command 90)" in done.stderr
    assert "workers, budget, ray, train, fault" in done.stderr
    done = launch(f"resume={run}", "learner.lr.depth=0.001", "budget.trajectories=1")
    assert done.returncode == EXIT_BAD_CONFIG
    assert "changes 1 key(s): learner.lr.depth (run 0.0001, this command 0.001)" in done.stderr
    assert snapshot(run) == before


def test_a_resume_may_change_the_documented_keys_and_repeat_the_runs_own(tmp_path):
    from macarons_launch.run_folder import resolved_config

    run = make_run(tmp_path / "run")
    # preset=tiny again changes nothing: the run's own command had it, and explorer.steps=3 after it.
    line = (f"resume={run}", "preset=tiny", "budget.trajectories=1", "budget.minutes=5", "ray.num_cpus=1",
            "train.poll_s=0.2", "workers=1")
    plain, folder, resumed = resolved_config(compose_config(*line), list(line))
    assert folder == run and resumed
    assert plain["budget"]["minutes"] == 5 and plain["ray"]["num_cpus"] == 1 and plain["train"]["poll_s"] == 0.2
    assert plain["explorer"]["steps"] == 3 and plain["preset_name"] == "tiny"
    before = snapshot(run)
    assert run_command(*line) == 0
    assert snapshot(run) == before          # its budget was reached already: nothing to run, nothing written


def test_a_resume_of_a_finished_run_writes_nothing(tmp_path, capsys):
    """`resume=<finished run>` rewrote config.yaml with this command's changeable keys (workers
    null, the progress bar back on) and replaced summary.json by a poorer one (no memory section,
    explorers, restarts or seconds)."""
    run = make_run(tmp_path / "run")
    summary = {"reason": "budget", "seconds": 61.5, "memory": {"committed_steps": 3}, "explorers": {"0": {}},
               "restarts": {"learner": 1, "explorers": {"0": 0}}, "trajectories": [{"trajectory": 0}]}
    (run / "summary.json").write_text(json.dumps(summary))
    before = snapshot(run)
    assert OmegaConf.load(run / "config.yaml").train.progress is False
    assert run_command(f"resume={run}") == 0
    assert snapshot(run) == before
    out = capsys.readouterr().out
    assert "run finished (budget already reached)" in out and f"nothing written: {run / 'summary.json'}" in out
    assert "written to" not in out


def test_without_the_runs_overrides_a_group_option_is_compared_key_by_key(tmp_path, capsys):
    run = make_run(tmp_path / "run")
    (run / OVERRIDES).unlink()              # a run made before overrides.yaml existed
    before = snapshot(run)
    assert run_command(f"resume={run}", "preset=tiny", "budget.trajectories=1") == EXIT_BAD_CONFIG
    err = capsys.readouterr().err
    tiny_steps = compose_config("preset=tiny").explorer.steps
    assert f"changes 1 key(s): explorer.steps (run 3, this command {tiny_steps})" in err
    assert snapshot(run) == before
    assert run_command(f"resume={run}", "budget.trajectories=1") == 0


class CreatesAFile:
    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_run_whose_checkpoint_would_run_code_is_refused_before_ray(tmp_path):
    run = make_run(tmp_path / "run")
    marker = tmp_path / "created_by_the_checkpoint"
    (run / "checkpoints").mkdir()
    torch.save({"format": FORMAT, "models": {}, "track": "rgb", "x": CreatesAFile(marker)},
               run / "checkpoints" / "latest.pt")
    before = snapshot(run)
    done = launch(f"resume={run}", "budget.trajectories=2")
    assert done.returncode == EXIT_BAD_CONFIG, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "latest.pt" in lines[0] and "weights_only=True" in lines[0], done.stderr
    assert "Started a local Ray" not in done.stderr + done.stdout
    assert not marker.exists()
    assert snapshot(run) == before


def test_an_evaluation_into_a_training_run_folder_is_refused(tmp_path, capsys):
    run = make_run(tmp_path / "run")
    before = snapshot(run)
    cfg = compose_config("preset=tiny", "task=evaluate", "policy=[random]", f"run_dir={run}")
    assert dispatch(cfg) == EXIT_BAD_CONFIG
    assert "config key 'run_dir'" in capsys.readouterr().err
    assert snapshot(run) == before


def test_a_resume_runs_the_runs_own_task(tmp_path, capsys):
    flights = make_run(tmp_path / "flights")
    replay = tmp_path / "replay"
    line = ["preset=tiny", "task=replay", f"memory.url={flights / 'memory.zarr'}", f"run_dir={replay}"]
    replay.mkdir()
    (replay / "config.yaml").write_text(OmegaConf.to_yaml(compose_config(*line), resolve=True))
    (replay / OVERRIDES).write_text(OmegaConf.to_yaml(OmegaConf.create(line)))
    # The command's default task is train; resuming a replay run replays.
    assert task_of(compose_config(f"resume={replay}")) == "replay"
    assert task_of(compose_config(f"resume={flights}")) == "train"
    before = snapshot(replay)
    assert run_command(f"resume={replay}", "task=train") == EXIT_BAD_CONFIG
    assert "task_name (run 'replay', this command 'train')" in capsys.readouterr().err
    assert snapshot(replay) == before
    (replay / "config.yaml").write_text((replay / "config.yaml").read_text().replace("task_name: replay",
                                                                                   "task_name: evaluate"))
    # An evaluation resumed stays an evaluation (tests/evaluation/test_eval_resume.py).
    assert task_of(compose_config(f"resume={replay}")) == "evaluate"
