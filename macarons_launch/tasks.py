"""The tasks a launch runs (task=train by default, task=replay, task=evaluate) and the exit
status each ends with. Configuration is read once, into the rooms' typed config objects; an
invalid value stops the run with a message naming the key and a non-zero exit status, before
any scene is loaded."""

from __future__ import annotations

import sys

from omegaconf import DictConfig

from macarons_config.errors import ConfigError
from macarons_config.safe_files import UnsafeFileError
from macarons_launch.evaluate import evaluate_task
from macarons_launch.signals import EXIT_TERMINATED, Terminated

EXIT_BAD_CONFIG = 2
EXIT_BAD_INPUT = 3
# The run went through but its learner could not train as owed: it refused more of the memory's
# items as damaged than learner.max_refused_share allows (summary.json's memory_refused).
EXIT_NOT_TRAINED = 4

# The objective of the last training job (mean ground-truth AUC of its last trajectories),
# returned by launch.main() so that a Hydra sweeper (e.g. Optuna) can optimise it.
LAST_OBJECTIVE: dict = {}


def _stop_status(summary: dict) -> int:
    refused = summary.get("memory_refused") or {}
    if refused.get("exceeded"):
        # Said even for a stopped run; "run finished" above it must not read as success.
        print(f"not trained as owed: {refused['message']}", file=sys.stderr)
    if summary.get("reason") == "terminated":
        return EXIT_TERMINATED
    return EXIT_NOT_TRAINED if refused.get("exceeded") else 0


def train_task(cfg: DictConfig, overrides=None) -> int:
    from macarons_launch.training import train_task as run

    summary = run(cfg, overrides)
    LAST_OBJECTIVE["value"] = summary.get("objective")
    return _stop_status(summary)


def replay_task(cfg: DictConfig, overrides=None) -> int:
    from macarons_launch.training import replay_task as run

    return _stop_status(run(cfg, overrides))


TASKS = {"evaluate": evaluate_task, "train": train_task, "replay": replay_task}


def dispatch(cfg: DictConfig, overrides: list[str] | None = None) -> int:
    """Run the configured task; returns the process exit status. overrides: the command line's
    (read from Hydra when it launched this job); a resume compares them with the run's."""
    from macarons_launch.config import command_overrides
    from macarons_launch.run_folder import task_of
    from scenes.mesh import MeshError

    try:
        task_name = task_of(cfg)
        if task_name not in TASKS:
            raise ConfigError("task_name", f"task {task_name!r} is not available (available: {sorted(TASKS)})")
        return TASKS[task_name](cfg, overrides if overrides is not None else command_overrides()) or 0
    except ConfigError as error:
        print(f"invalid configuration: {error}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    except MeshError as error:
        print(f"invalid scene input: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Terminated:
        # SIGTERM while the run started (signals): unwound, nothing run, the run folder released.
        print("stopped by SIGTERM while the run started: nothing was run; the run folder and memory are released "
              "and the Ray it started is shut down", file=sys.stderr)
        return EXIT_TERMINATED
    except UnsafeFileError as error:
        # A link where a run file goes, found at the write itself (the launch checks the run
        # folder for links before anything is written; this is one planted since).
        print(f"refused: {error}", file=sys.stderr)
        return EXIT_BAD_CONFIG
