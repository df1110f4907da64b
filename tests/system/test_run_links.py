"""No run file is written through a symbolic link (issue 26, item 1). A link planted where a run
file goes (the lock files, config.yaml, summary.json, a checkpoint folder, a metrics file, an
evaluation's trajectories folder) is refused in one line naming it, exit status 2, before
anything is written: the link's target and the run folder stay byte for byte as they were.
Each writer of the run's files refuses a link too, should one be planted after the check. No
Ray: every launch here is refused, or stops at once (budget already reached)."""

import json
import os
import shutil
import subprocess

import pytest

from macarons_config.safe_files import UnsafeFileError
from macarons_launch.tasks import EXIT_BAD_CONFIG

from system_config import compose_config, make_run, run_command, snapshot

PRECIOUS = "precious\n"


def _victim(tmp_path, name="victim"):
    victim = tmp_path / "elsewhere" / name
    victim.parent.mkdir(exist_ok=True)
    victim.write_text(PRECIOUS)
    return victim


@pytest.mark.parametrize("planted", ["run.lock", "memory.zarr.lock", "config.yaml", "summary.json",
                                     "run_state.json", "ray_processes.json", "metrics/learner.csv",
                                     "checkpoints"])
def test_a_resume_through_a_planted_link_is_refused_naming_it_and_writes_nothing(tmp_path, capsys, planted):
    run = make_run(tmp_path / "run")
    link = run / planted
    if link.exists():
        # The run's own file, moved (config.yaml, run_state.json): a resume would read it through
        # the link, then write it back there.
        victim = tmp_path / "elsewhere" / link.name
        victim.parent.mkdir()
        shutil.move(link, victim)
    elif planted == "checkpoints":
        victim = tmp_path / "elsewhere" / "folder"
        victim.mkdir(parents=True)
        (victim / "notes.txt").write_text(PRECIOUS)
    else:
        victim = _victim(tmp_path)
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(victim)
    target = snapshot(tmp_path / "elsewhere")
    before = snapshot(run)
    capsys.readouterr()
    assert run_command(f"resume={run}", "budget.trajectories=1", "budget.minutes=7") == EXIT_BAD_CONFIG
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{link} is a symbolic link" in err[0] and "config key 'resume'" in err[0], err
    assert snapshot(tmp_path / "elsewhere") == target
    assert snapshot(run) == before and link.is_symlink()
    assert not (run / "run.lock").exists() or planted == "run.lock"


def test_a_new_launch_into_a_folder_holding_a_link_is_refused(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    victim = _victim(tmp_path)
    (run / "summary.json").symlink_to(victim)
    assert run_command("preset=tiny", f"run_dir={run}", "train.progress=false") == EXIT_BAD_CONFIG
    assert f"{run / 'summary.json'} is a symbolic link" in capsys.readouterr().err
    assert victim.read_text() == PRECIOUS and sorted(os.listdir(run)) == ["summary.json"]


def test_an_evaluation_into_a_folder_whose_trajectories_are_a_link_is_refused(tmp_path, capsys):
    from macarons_launch.tasks import dispatch

    run = tmp_path / "run"
    run.mkdir()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (run / "trajectories").symlink_to(elsewhere, target_is_directory=True)
    cfg = compose_config("preset=tiny", "task=evaluate", "policy=[random]", "evaluation.n_starts=1",
                         "scene.procedural=[{family:castle,seed:0}]", f"run_dir={run}")
    assert dispatch(cfg) == EXIT_BAD_CONFIG
    assert f"{run / 'trajectories'} is a symbolic link" in capsys.readouterr().err
    assert os.listdir(elsewhere) == [] and sorted(os.listdir(run)) == ["trajectories"]


def test_each_writer_of_a_run_file_refuses_a_link(tmp_path):
    """Links planted after the launch's check: every writer refuses them at the write."""
    import torch

    from learner.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
    from learner.service import MetricsLog
    from macarons_launch.processes import RECORD, ProcessRecord, stop_leftovers
    from macarons_launch.recorder import Recorder, write_run_state

    victim = _victim(tmp_path)
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "metrics").mkdir()
    links = {"checkpoints/latest.pt": lambda: save_checkpoint({"x": torch.zeros(2)}, run / "checkpoints/latest.pt"),
             "metrics/learner.csv": lambda: MetricsLog(run),
             "metrics/trajectories.csv": lambda: Recorder(run),
             "run_state.json": lambda: write_run_state(run, {0: 1}),
             RECORD: lambda: ProcessRecord(run).refresh()}
    child = subprocess.Popen(["sleep", "60"])       # a process for the record to list
    try:
        for name, write in links.items():
            (run / name).symlink_to(victim)
            with pytest.raises(UnsafeFileError, match=f"{run / name} is a symbolic link"):
                write()
            (run / name).unlink()
            assert victim.read_text() == PRECIOUS, name
    finally:
        child.kill()
        child.wait()
    # Read as the run's own: a checkpoint or a process record through a link is refused too.
    (run / "checkpoints" / "latest.pt").symlink_to(victim)
    with pytest.raises(CheckpointError, match="latest.pt is a symbolic link"):
        load_checkpoint(run / "checkpoints" / "latest.pt")
    record = tmp_path / "elsewhere" / "record.json"
    record.write_text(json.dumps({"format": "macarons-ray-processes/1", "processes": []}))
    (run / RECORD).symlink_to(record)
    assert stop_leftovers(run) == [] and (run / RECORD).is_symlink() and record.exists()
    # No temporary file left anywhere.
    assert not [p for p in run.rglob("*.tmp")]
