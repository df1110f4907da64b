"""Entry point: compose the Hydra config, validate it, dispatch the task.

Wiring only: each task's body lives in its room (evaluation/task.py for
``task=evaluate``); ``task=train`` (default) and ``task=replay`` run the distributed system
(launch_train.py, launch_supervisor.py: Ray only there and in the thin actor wrappers).
Configuration is read here, once, into the rooms' typed config objects; an invalid value
stops the run with a message naming the key and a non-zero exit status, before any scene
is loaded.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from conf_errors import ConfigError

EXIT_BAD_CONFIG = 2
EXIT_BAD_INPUT = 3


def run_dir_of(cfg: DictConfig) -> Path:
    """``run_dir`` when set, else Hydra's output folder for this job."""
    if cfg.get("run_dir"):
        return Path(str(cfg.run_dir)).expanduser().resolve()
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def _plain(node):
    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node


def check_scene_files(scenes_config) -> None:
    """Every scene file exists, checked before the first (slow) scene is built."""
    for scene in scenes_config.scenes:
        if scene.source == "file" and not Path(scene.path).is_file():
            raise ConfigError("scene.files", f"scene {scene.name!r}: file not found: {scene.path}")


def check_scenes(scenes_config, stream=sys.stdout) -> None:
    """Every scene built once before a training run starts Ray (as task=evaluate loads them all
    before it flies): a mesh file that cannot be read, or scene settings that leave no usable
    pose, stop the run here with the scene named, not inside an explorer after Ray and the
    learner have started and left a memory and a checkpoint behind. One scene at a time, each
    dropped after its check (the explorers build their own)."""
    from scenes.mesh import MeshError
    from scenes.scene import build_scene, scene_mesh_for

    check_scene_files(scenes_config)
    print(f"checking {len(scenes_config.scenes)} scene(s) before Ray starts", file=stream, flush=True)
    for scene in scenes_config.scenes:
        try:
            build_scene(scene_mesh_for(scene), scene, scenes_config.camera, scene.name)
        except (MeshError, ConfigError):
            raise
        except ValueError as error:          # no usable pose: the scene's settings
            raise ConfigError("scene.settings", str(error)) from error


def evaluate_task(cfg: DictConfig, overrides=None) -> None:
    from evaluation.config import EvaluationConfig
    from scenes.config import ScenesConfig
    from workers.planner import PlannerSettings

    plain = _plain(cfg)
    config = EvaluationConfig.from_cfg(plain, planners=PlannerSettings.from_cfg)
    scenes_config = ScenesConfig.from_cfg(plain)
    check_scene_files(scenes_config)
    run_dir = run_dir_of(cfg)
    saved = run_dir / "config.yaml"
    other = OmegaConf.load(saved).get("task_name") if saved.is_file() else None
    if other not in (None, "evaluate"):
        raise ConfigError("run_dir", f"{run_dir} holds a task={other} run; an evaluation would overwrite its "
                                     f"config.yaml: use another run_dir")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))

    workers = plain.get("workers")
    if workers is None:
        workers = os.cpu_count() or 1           # evaluation's default: every core
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("workers", f"must be an integer >= 1 (evaluation workers) or null (every core), "
                                     f"got {workers!r}")
    from evaluation.task import run_task

    if workers == 1:
        run_task(scenes_config, config, run_dir)
    else:
        from launch_evaluate import fly_on_ray

        print(f"evaluation over {workers} Ray actors", flush=True)
        run_task(scenes_config, config, run_dir, fly=fly_on_ray(workers, run_dir))


# The objective of the last training job (mean ground-truth AUC of its last trajectories),
# returned by main() so that a Hydra sweeper (e.g. Optuna) can optimise it.
LAST_OBJECTIVE: dict = {}


def _stop_status(summary: dict) -> int:
    from launch_signals import EXIT_TERMINATED

    return EXIT_TERMINATED if summary.get("reason") == "terminated" else 0


def train_task(cfg: DictConfig, overrides=None) -> int:
    from launch_train import train_task as run

    summary = run(cfg, overrides)
    LAST_OBJECTIVE["value"] = summary.get("objective")
    return _stop_status(summary)


def replay_task(cfg: DictConfig, overrides=None) -> int:
    from launch_train import replay_task as run

    return _stop_status(run(cfg, overrides))


TASKS = {"evaluate": evaluate_task, "train": train_task, "replay": replay_task}


def dispatch(cfg: DictConfig, overrides: list[str] | None = None) -> int:
    """Run the configured task; returns the process exit status. overrides: the command line's
    (read from Hydra when it launched this job); a resume compares them with the run's."""
    from launch_run_folder import command_overrides, task_of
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


def expand_aliases(argv: list[str]) -> list[str]:
    """Command-line shorthands Hydra cannot express: ``memory=<path>`` names the memory to
    use (``memory.url=<path>``), since ``memory`` itself is the preset's section of the
    memory store's settings. A dict value (``memory={...}``) is left to Hydra."""
    expanded = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if sep and key in ("memory", "+memory", "++memory") and value and not value.startswith("{"):
            arg = f"memory.url={value}"
        expanded.append(arg)
    return expanded


def command_line_error(argv: list[str]) -> str | None:
    """Hydra's refusal of an override (an unknown key, an unknown group option, bad syntax), or
    None. Hydra itself reports those with exit status 1 once it runs; composing the overrides
    first gives them exit status 2, as every other configuration error. Each value of a sweep
    (`-m a=1,2`) is composed; `hydra` settings and Hydra's own flags are left to Hydra."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if any(arg.startswith("-") and arg not in ("-m", "--multirun") for arg in argv):
        return None
    lines = [arg for arg in argv if not arg.startswith("-")]
    try:
        parsed = [o for o in OverridesParser.create().parse_overrides(lines)
                  if not o.key_or_group.startswith("hydra")]
        choices = []
        for override in parsed:
            if not override.is_sweep_override():
                choices.append([override.input_line])
                continue
            try:
                values = list(override.sweep_string_iterator())
            except Exception:                  # an interval (a sweeper's search space): any number
                values = ["null"]
            choices.append([f"{override.get_key_element()}={value}" for value in values])
        first = [options[0] for options in choices]
        variants = [first] + [first[:i] + [option] + first[i + 1:]
                              for i, options in enumerate(choices) for option in options[1:]]
        with initialize_config_dir(config_dir=str(Path(__file__).resolve().parent / "conf"), version_base=None):
            for variant in variants:
                compose("config", overrides=variant)
    except (HydraException, OmegaConfBaseException) as error:
        return str(error)
    return None


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig):
    LAST_OBJECTIVE.clear()
    status = dispatch(cfg)
    if status:
        raise SystemExit(status)
    return LAST_OBJECTIVE.get("value")


if __name__ == "__main__":
    sys.argv[1:] = expand_aliases(sys.argv[1:])
    refused = command_line_error(sys.argv[1:])
    if refused:
        print(f"invalid configuration: {refused}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_CONFIG)
    main()
