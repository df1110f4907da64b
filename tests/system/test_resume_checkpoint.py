"""A resume needs its learner checkpoint (issue 26, item 2): a resume whose
checkpoints/latest.pt is missing or cannot be read would start a fresh learner in place of the
run's (update counts from 1 again, trained networks replaced), so it is refused naming the file
(exit status 2, nothing written), unless the run starts its learner from learner.initial_weights
(a missing checkpoint) or the command says learner.fresh_on_resume=true; then the console and
summary.json say so, and an unreadable checkpoint is kept beside. The run itself is not flown
here: the supervisor is replaced by one that records what the learner would find."""

import json
from dataclasses import replace

import pytest

import macarons_launch.training as training
from macarons_config.errors import ConfigError
from macarons_launch.tasks import EXIT_BAD_CONFIG

from system_config import make_run, run_command, snapshot

GARBAGE = b"not a checkpoint at all"


@pytest.fixture
def supervised(monkeypatch):
    """Replaces the run's actors: records, for each accepted run, whether checkpoints/latest.pt
    was there for the learner to restore, and returns a summary with nothing flown."""
    seen = []

    def run(plan, task):
        seen.append((plan.run_dir / "checkpoints" / "latest.pt").exists())
        return {"reason": "budget", "seconds": 0.0, "task": task, "finished_trajectories": {}, "learner": None,
                "explorers": {}, "restarts": {"learner": 0, "explorers": {}}, "trajectories": []}

    monkeypatch.setattr(training, "_supervised", run)
    return seen


def test_a_resume_without_its_checkpoint_is_refused_naming_it_and_writes_nothing(tmp_path, capsys, supervised):
    run = make_run(tmp_path / "run")
    before = snapshot(run)
    assert run_command(f"resume={run}", "budget.trajectories=2") == EXIT_BAD_CONFIG
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{run / 'checkpoints' / 'latest.pt'} is missing" in err[0], err
    assert "learner.fresh_on_resume=true" in err[0]
    assert supervised == [] and snapshot(run) == before


def test_a_resume_with_an_unreadable_checkpoint_is_refused_unless_asked_to_start_fresh(tmp_path, capsys,
                                                                                        supervised):
    run = make_run(tmp_path / "run")
    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "latest.pt").write_bytes(GARBAGE)
    before = snapshot(run)
    assert run_command(f"resume={run}", "budget.trajectories=2") == EXIT_BAD_CONFIG
    err = capsys.readouterr().err
    assert "latest.pt cannot be read" in err and "learner.fresh_on_resume=true" in err
    assert supervised == [] and snapshot(run) == before
    assert run_command(f"resume={run}", "budget.trajectories=2", "learner.fresh_on_resume=true") == 0
    out = capsys.readouterr().out
    assert supervised == [False]                       # the learner found no checkpoint: it starts fresh
    assert (run / "checkpoints" / "latest.pt.unreadable").read_bytes() == GARBAGE
    line = next(line for line in out.splitlines() if line.startswith("learner: "))
    assert "latest.pt cannot be read" in line and "learner.fresh_on_resume=true" in line
    assert json.loads((run / "summary.json").read_text())["fresh_learner"] == line
    # The permission was that command's: the next resume without it is refused again.
    (run / "checkpoints" / "latest.pt.unreadable").rename(run / "checkpoints" / "latest.pt")
    assert run_command(f"resume={run}", "budget.trajectories=3") == EXIT_BAD_CONFIG


def test_a_missing_checkpoint_with_fresh_on_resume_starts_fresh_and_says_so(tmp_path, capsys, supervised):
    run = make_run(tmp_path / "run")
    assert run_command(f"resume={run}", "budget.trajectories=2", "learner.fresh_on_resume=true") == 0
    assert supervised == [False]
    out = capsys.readouterr().out
    assert f"learner: {run / 'checkpoints' / 'latest.pt'} is missing; the learner starts fresh" in out


def test_initial_weights_start_a_resume_whose_checkpoint_is_missing_not_one_that_cannot_be_read(tmp_path):
    from macarons_launch.config import plain_config
    from macarons_launch.plan import plan_of

    from system_config import RUN, compose_config

    plan = plan_of(plain_config(compose_config(*RUN, f"run_dir={tmp_path}")), tmp_path, True, "train")
    with_weights = replace(plan, learner=replace(plan.learner, config=replace(plan.learner.config,
                                                                              initial_weights="/w/start.pt")))
    checkpoint = tmp_path / "checkpoints" / "latest.pt"
    assert "starts from learner.initial_weights (/w/start.pt)" in training.fresh_start(with_weights, checkpoint, None)
    with pytest.raises(ConfigError, match="latest.pt is missing"):
        training.fresh_start(plan, checkpoint, None)
    with pytest.raises(ConfigError, match="cannot be continued: damaged"):
        training.fresh_start(with_weights, checkpoint, "damaged")
