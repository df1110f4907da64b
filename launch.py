"""Entry point: compose the Hydra config, validate it, dispatch the task.

Wiring only: each task's body lives in its room (evaluation/task.py for
``task=evaluate``); ``task=train`` (default) and ``task=replay`` run the distributed system
(launch_train.py, launch_supervisor.py: Ray only there and in the thin actor wrappers). Configuration is read here, once, into the rooms' typed
config objects; an invalid value stops the run with a message naming the key
and a non-zero exit status, before any scene is loaded.
"""

from __future__ import annotations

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


def evaluate_task(cfg: DictConfig) -> None:
    from evaluation.config import EvaluationConfig
    from scenes.config import ScenesConfig

    plain = _plain(cfg)
    config = EvaluationConfig.from_cfg(plain)
    scenes_config = ScenesConfig.from_cfg(plain)
    check_scene_files(scenes_config)
    run_dir = run_dir_of(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))

    from evaluation.task import run_task

    run_task(scenes_config, config, run_dir)


# The objective of the last training job (mean ground-truth AUC of its last trajectories),
# returned by main() so that a Hydra sweeper (e.g. Optuna) can optimise it.
LAST_OBJECTIVE: dict = {}


def train_task(cfg: DictConfig) -> None:
    from launch_train import train_task as run

    LAST_OBJECTIVE["value"] = run(cfg).get("objective")


def replay_task(cfg: DictConfig) -> None:
    from launch_train import replay_task as run

    run(cfg)


TASKS = {"evaluate": evaluate_task, "train": train_task, "replay": replay_task}


def dispatch(cfg: DictConfig) -> int:
    """Run the configured task; returns the process exit status."""
    from scenes.mesh import MeshError

    task_name = cfg.get("task_name")
    if task_name not in TASKS:
        print(f"config key 'task_name': task {task_name!r} is not available "
              f"(available: {sorted(TASKS)})", file=sys.stderr)
        return EXIT_BAD_CONFIG
    try:
        TASKS[task_name](cfg)
    except ConfigError as error:
        print(f"invalid configuration: {error}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    except MeshError as error:
        print(f"invalid scene input: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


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


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig):
    LAST_OBJECTIVE.clear()
    status = dispatch(cfg)
    if status:
        raise SystemExit(status)
    return LAST_OBJECTIVE.get("value")


if __name__ == "__main__":
    sys.argv[1:] = expand_aliases(sys.argv[1:])
    main()
