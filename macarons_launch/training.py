"""task=train and task=replay: the driver of the distributed system (wiring only).

Reads the configuration into the rooms' typed configs (plan.plan_of: every error before Ray
starts), claims the run folder (run_folder.Claim), creates or opens the memory, starts Ray
(ray_local), hands the actors to the supervisor (supervisor.Supervisor: one learner actor and
`workers` explorer actors, restarted when they die, stopped at the budget or on Ctrl-C with a
final checkpoint), writes the summary (recorder) and prints it (display), and shuts Ray down
(also between the jobs of a -m sweep). The rooms stay plain classes: learner/service.py,
workers/service.py.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from macarons_config.errors import ConfigError
from macarons_config.safe_files import write_atomic, write_new
from macarons_launch.display import summary_lines, track_line
from macarons_launch.memory import open_memory
from macarons_launch.plan import SystemPlan, plan_of
from macarons_launch.recorder import (complete_summary, finished_trajectories, refused_record,
                                      remaining_trajectories, trajectory_rows, write_summary)
from macarons_launch.run_folder import OVERRIDES, Claim, resolved_config
from macarons_launch.signals import StopSignals, Terminated, sigterm_stops


def train_task(cfg, overrides: list[str] | None = None) -> dict:
    """Run training; returns the summary (also written to <run_dir>/summary.json). overrides:
    the command line's (run_folder.resolved_config). SIGTERM stops it from the first second
    (signals): during the start-up it raises signals.Terminated once the run folder is released
    and the Ray it started shut down (tasks.dispatch: exit status 143)."""
    with sigterm_stops() as signals:
        plain, run_dir, resumed = resolved_config(cfg, overrides)
        plan = plan_of(plain, run_dir, resumed, "train")
        return _run(plan, plain, "train", overrides, signals)


def replay_task(cfg, overrides: list[str] | None = None) -> dict:
    """Replay an existing memory with the learner alone; returns the summary."""
    with sigterm_stops() as signals:
        plain, run_dir, resumed = resolved_config(cfg, overrides)
        if not (plain.get("memory") or {}).get("url") and not resumed:
            raise ConfigError("memory.url", "task=replay needs an existing memory: memory.url=<path to memory.zarr>")
        plan = plan_of(plain, run_dir, resumed, "replay")
        return _run(plan, plain, "replay", overrides, signals)


@dataclass(frozen=True)
class Checked:
    """What _checks found. state: the learner checkpoint's (None: none to continue); checkpoint:
    its path; spent: the trajectories budget is spent already (nothing to run); fresh: the
    console line of a resume whose learner starts fresh (fresh_start), None otherwise;
    set_aside: the unreadable checkpoint that a fresh start moves out of the way."""

    state: dict | None
    checkpoint: Path
    spent: bool
    fresh: str | None = None
    set_aside: bool = False


def _checks(plan: SystemPlan, task: str) -> Checked:
    """Everything that can refuse the run, read-only, under the run folder's lock."""
    from memory_store.errors import MemoryStoreError

    try:
        open_memory(plan, task, write=False)
    except MemoryStoreError as error:
        raise ConfigError("memory.url", str(error)) from error
    from learner.checkpoint import LATEST

    checkpoint = plan.run_dir / "checkpoints" / LATEST
    state, unreadable = None, None
    if checkpoint.exists():
        from learner.checkpoint import CheckpointError, load_checkpoint

        try:
            state = load_checkpoint(checkpoint)
        except CheckpointError as error:
            unreadable = str(error)
        # Checkpoints written before tracks existed were all RGB-only.
        if state is not None and state.get("track", "rgb") != plan.track:
            raise ConfigError("track", f"the learner checkpoint {checkpoint} was trained in track "
                                       f"{state.get('track', 'rgb')!r}, this run's track is {plan.track!r}: "
                                       f"a run keeps its track (use another run_dir)")
    spent = False
    if task == "train" and plan.budget.trajectories is not None:
        finished = finished_trajectories(plan.run_dir)
        spent = not any(remaining_trajectories(plan.budget.trajectories, plan.workers, finished).values())
    fresh = None
    if plan.resumed and state is None and not spent:
        fresh = fresh_start(plan, checkpoint, unreadable)
    elif unreadable is not None:
        raise ConfigError("resume", f"the run's learner checkpoint cannot be continued: {unreadable}")
    if task == "train" and not spent:
        from macarons_launch.scene_checks import check_scenes

        check_scenes(plan.explorer.scenes)
    return Checked(state, checkpoint, spent, fresh, set_aside=unreadable is not None)


FRESH_KEY = "learner.fresh_on_resume"


def fresh_start(plan: SystemPlan, checkpoint: Path, unreadable: str | None) -> str:
    """A resume whose checkpoint is missing (unreadable None) or cannot be read (unreadable: why)
    would lose the run's learner (its weights, optimisers, update counts): refused (ConfigError,
    naming the file), unless the run starts its learner from learner.initial_weights (a missing
    checkpoint only) or the command says learner.fresh_on_resume=true. Returns the console line
    saying how the learner starts instead."""
    config = plan.learner.config
    if unreadable is None:
        if config.initial_weights is not None:
            return (f"learner: {checkpoint} is missing; the learner starts from learner.initial_weights "
                    f"({config.initial_weights}), its update counts at 0")
        if config.fresh_on_resume:
            return (f"learner: {checkpoint} is missing; the learner starts fresh ({FRESH_KEY}=true), its update "
                    f"counts at 0")
        raise ConfigError("resume", f"{checkpoint} is missing: a resume continues the run's learner from it (its "
                                    f"weights, optimisers and update counts). To start the learner fresh instead, "
                                    f"pass {FRESH_KEY}=true")
    if config.fresh_on_resume:
        return (f"learner: {unreadable}; the learner starts fresh ({FRESH_KEY}=true), its update counts at 0 "
                f"(the file is kept as {_set_aside_name(checkpoint)})")
    raise ConfigError("resume", f"the run's learner checkpoint cannot be continued: {unreadable}. To start the "
                                f"learner fresh instead, pass {FRESH_KEY}=true (the file is kept beside)")


def _set_aside_name(checkpoint: Path) -> Path:
    return checkpoint.with_name(f"{checkpoint.name}.unreadable")


def _run(plan: SystemPlan, plain: dict, task: str, overrides: list[str] | None = None,
         signals: StopSignals | None = None) -> dict:
    """Claim the run folder, check, and only then write into it and run."""
    claim = Claim(plan.run_dir, plan.memory_url if task == "train" else None, "resume" if plan.resumed else "run_dir")
    try:
        checked = _checks(plan, task)
    except BaseException:
        claim.refuse()
        raise
    try:
        for line in claim.accept():
            print(line, flush=True)
        return _accepted(plan, plain, task, overrides, checked, signals)
    finally:
        claim.release()


def _accepted(plan: SystemPlan, plain: dict, task: str, overrides, checked: Checked,
              signals: StopSignals | None = None) -> dict:
    from memory_store.errors import MemoryStoreError

    if checked.spent:
        return _budget_already_reached(plan, plain, task, checked)
    if checked.set_aside:
        # Kept for whoever wants to look at it; the learner then finds no checkpoint and starts fresh.
        os.replace(checked.checkpoint, _set_aside_name(checked.checkpoint))
    if checked.fresh:
        print(checked.fresh, flush=True)
    write_atomic(plan.run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(plain)))
    if overrides is not None and not plan.resumed and not (plan.run_dir / OVERRIDES).exists():
        # The command that made the run: a resume's overrides are read as changes to it (a
        # resume's own do not make the run's config, so a run without the file stays without).
        write_new(plan.run_dir / OVERRIDES, OmegaConf.to_yaml(OmegaConf.create(list(overrides))))
    try:
        store = open_memory(plan, task)
    except MemoryStoreError as error:
        raise ConfigError("memory.url", str(error)) from error
    inserted_before = _inserted(store)
    print(track_line(plan, plain), flush=True)
    try:
        summary = _supervised(plan, task)
    except SystemExit as stop:
        # Ray's own SIGTERM handler, in place while Ray starts: it has stopped what it started.
        raise Terminated() from stop
    if signals is not None:
        signals.stopping()          # the run has stopped: a SIGTERM now must not cut its summary short
    if checked.fresh:
        summary["fresh_learner"] = checked.fresh
    # How much of what the learner drew was refused as damaged; tasks ends the run non-zero over the limit.
    summary["memory_refused"] = refused_record(summary.get("learner"), plan.learner.config.max_refused_share,
                                               plan.memory_url)
    summary = write_summary(summary, plan, inserted_before, _inserted(store))
    print(summary_lines(summary, plan))
    return summary


def _budget_already_reached(plan: SystemPlan, plain: dict, task: str, checked: Checked) -> dict:
    """The run's trajectories budget was spent in earlier sessions: no Ray, no new trajectory, and
    nothing written. config.yaml and summary.json stay the last session's: this command's
    changeable keys (its workers, its progress bar) are not the run's, and its summary would hold
    less than that session's (no memory section, no explorers, no restarts, no seconds). The
    summary is printed and returned, not saved."""
    from memory_store.errors import MemoryStoreError

    try:
        store = open_memory(plan, task, write=False)
    except MemoryStoreError as error:
        raise ConfigError("memory.url", str(error)) from error
    inserted = _inserted(store) if store is not None else 0
    print(track_line(plan, plain), flush=True)
    finished = finished_trajectories(plan.run_dir)
    summary = {"reason": "budget already reached", "seconds": 0.0, "task": task,
               "finished_trajectories": {str(k): v for k, v in sorted(finished.items())},
               "learner": _checkpoint_status(checked.state, checked.checkpoint), "explorers": {},
               "restarts": {"learner": 0, "explorers": {}},
               "trajectories": trajectory_rows(plan.run_dir)}
    summary = complete_summary(summary, plan, inserted, inserted)
    lines = summary_lines(summary, plan).splitlines()
    # Nothing of this session went to the run folder: say so instead of where it was written.
    lines = [line for line in lines if not line.startswith("  written to ")]
    print("\n".join(lines + [f"  nothing written: {plan.run_dir / 'summary.json'} is the last session's; a larger "
                              f"budget.trajectories continues the run"]))
    return summary


def _supervised(plan: SystemPlan, task: str) -> dict:
    """The run's actors under the supervisor, on the run's Ray; returns the supervisor's summary."""
    import signal

    from macarons_launch.ray_local import ray_for_run
    from macarons_launch.supervisor import Supervisor

    # Ctrl-C must reach the supervisor (a background shell start ignores SIGINT otherwise);
    # it then stops the run cleanly with a final checkpoint.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
    with ray_for_run(plan.run_dir, plan.ray_address, plan.ray_cpus, plan.ray_log_to_console) as processes:
        return Supervisor(plan, task, processes).run()


def _checkpoint_status(state: dict | None, path: Path) -> dict | None:
    """The learner's counters as its checkpoint holds them (what a stopped learner would say)."""
    if state is None:
        return None
    return {"updates": dict(state["updates"]), "version": int(state["version"]),
            "last_loss": dict(state.get("last_loss") or {}), "checkpoint": str(path)}


def _inserted(store) -> int:
    return int(sum(s.inserted_steps for s in store.stats(with_bytes=False).values()))
