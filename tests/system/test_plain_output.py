"""When stdout is not a terminal, training and evaluation print plain lines: one per finished
trajectory, and a heartbeat at most every 30 s (macarons_launch.display.Heartbeat, evaluation.runner)."""

import io

import numpy as np

from evaluation.runner import Progress, Trajectory
from macarons_launch.display import Heartbeat, heartbeat_line


class Clock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


PROGRESS = {0: {"scene": "castle_0", "trajectory": 2, "step": 41}, 1: {"scene": "temple_1", "trajectory": 1, "step": 7}}
STATUS = {"updates": {"depth": 10, "occupancy": 4, "coverage": 16}, "version": 3}
MEMORY = {"committed_steps": 148, "trajectories": 4, "inserted_steps": 148, "bytes": 3 * 2**20}


def test_the_heartbeat_line_says_steps_updates_version_and_memory():
    line = heartbeat_line(PROGRESS, STATUS, MEMORY, 95.0)
    assert line.startswith("[1:35 elapsed, ETA -] ")
    assert "0: castle_0 trajectory 2 step 41; 1: temple_1 trajectory 1 step 7" in line
    assert "depth 10, occupancy 4, coverage 16, weights version 3" in line
    assert "memory 148 steps in 4 trajectories, 3.0 MiB" in line


def test_a_heartbeat_at_most_every_30_seconds():
    clock, stream = Clock(), io.StringIO()
    beat = Heartbeat(True, 30.0, stream, clock)
    for dt in (0, 10, 19.9, 0.2, 29.8, 0.3):      # at 0, 30.1 and 60.2 s since the first
        clock.now += dt
        beat.update(PROGRESS, STATUS, MEMORY)
    lines = stream.getvalue().splitlines()
    assert [line.split(" elapsed")[0] for line in lines] == ["[0:00", "[0:30", "[1:00"]
    silent = io.StringIO()
    Heartbeat(False, 30.0, silent, clock).update(PROGRESS, STATUS, MEMORY)
    assert silent.getvalue() == ""


def test_evaluation_prints_a_line_per_trajectory_and_heartbeats_when_not_a_terminal():
    clock, stream = Clock(), io.StringIO()
    progress = Progress(True, total=20, stream=stream, clock=clock)
    coverage = np.linspace(0.1, 0.7, 11)
    trajectory = Trajectory("fortress", "volumetric", 2, 77, 0, np.zeros((1, 4, 4)), np.ones(1, bool),
                            np.zeros(1, int), np.arange(11), coverage, float(coverage.mean()), 12.4)
    with progress as advance:
        advance(description="fortress / volumetric / start 2")
        for _ in range(10):
            clock.now += 4.0                            # a heartbeat once 30 s have passed
            advance()
        progress.finished(trajectory, 3, 40)
    lines = stream.getvalue().splitlines()
    assert lines[0] == "[0:32] fortress / volumetric / start 2: 8/20 NBV steps of the evaluation done"
    assert lines[1] == ("[0:40] trajectory 3/40 fortress / volumetric / start 2: AUC 0.400, "
                        "final coverage 0.700, 12 s")
    assert len(lines) == 2


def test_the_heartbeat_says_step_of_steps_elapsed_and_the_runs_eta():
    from macarons_launch.display import Pace, run_eta_s

    progress = {0: {"scene": "castle_0", "trajectory": 2, "step": 40, "steps_per_s": 0.5},
                1: {"scene": "temple_1", "trajectory": 1, "step": 90, "steps_per_s": 2.0}}
    # Explorer 0 owes 2 trajectories (60 steps of this one, then 100): 320 s; explorer 1 owes 1: 5 s.
    assert run_eta_s(progress, {0: 2, 1: 1}, 100, 95.0, None) == 320.0
    assert run_eta_s(progress, {0: 2, 1: 1}, 100, 95.0, 3.0) == 85.0          # the minutes budget first
    assert run_eta_s(progress, {0: None, 1: None}, 100, 95.0, None) is None    # unbounded
    assert run_eta_s({0: {**progress[0], "steps_per_s": 0}}, {0: 1}, 100, 5.0, None) is None   # no rate yet
    pace = Pace(progress, 100, {0: 2, 1: 1}, 95.0, None)
    line = heartbeat_line(progress, STATUS, MEMORY, 95.0, pace.steps_per_trajectory, pace.eta_s)
    assert line.startswith("[1:35 elapsed, ETA 5:20] ")
    assert "0: castle_0 trajectory 2 step 40/100; 1: temple_1 trajectory 1 step 90/100" in line
    clock, stream = Clock(), io.StringIO()
    Heartbeat(True, 30.0, stream, clock).update(progress, STATUS, MEMORY, pace)
    assert stream.getvalue().startswith("[0:00 elapsed, ETA 5:20] ")


def test_the_summary_is_plain_rounded_lines_not_python_dicts():
    from types import SimpleNamespace

    from macarons_launch.display import summary_lines

    summary = {"reason": "budget", "seconds": 125.3, "finished_trajectories": {"0": 2, "1": 1}, "inserted_steps": 30,
               "inserted_steps_before": 10, "trajectories": [],
               "learner": {"updates": {"depth": 10, "occupancy": 4}, "version": 3,
                           "last_loss": {"depth": 0.123456789, "occupancy": None}}}
    text = summary_lines(summary, SimpleNamespace(track="rgb", workers=2, run_dir="/r", memory_url="/r/m"))
    lines = text.splitlines()
    assert lines[0] == "run finished (budget) in 2:05, track rgb"
    assert lines[1].endswith("all sessions of the run: 0: 2, 1: 1")
    assert "updates: depth 10, occupancy 4; weights version 3" in text
    assert "last losses: depth 0.1235, occupancy -" in text
    assert "{" not in text and "0.123456789" not in text


def test_a_stopped_run_says_how_to_continue_it():
    from types import SimpleNamespace

    from macarons_launch.display import summary_lines

    summary = {"reason": "interrupted", "seconds": 5.0, "inserted_steps": 3, "inserted_steps_before": 0,
               "trajectories": [], "learner": {}}
    plan = SimpleNamespace(track="rgb", workers=1, run_dir="/runs/my run", memory_url="/runs/my run/memory.zarr")
    assert summary_lines(summary, plan).splitlines()[-1] == "  continue it with: python launch.py resume='/runs/my run'"
    finished = summary_lines({**summary, "reason": "budget"}, plan)
    assert "resume=" not in finished
