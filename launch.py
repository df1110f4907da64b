"""Entry point: compose the Hydra config, validate it, dispatch the task.

Wiring only, and thin: the launch wiring is the package macarons_launch (tasks: dispatch and
exit statuses; training, supervisor, recorder, display: task=train and task=replay on Ray;
evaluate: task=evaluate; plan: every room's config read before Ray starts), and each task's
body lives in its room (evaluation/task.py, learner/service.py, workers/service.py). Hydra
composes the config from conf/ beside this file.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from macarons_launch.command_line import command_line_error, expand_aliases
from macarons_launch.help import project_help
from macarons_launch.tasks import EXIT_BAD_CONFIG, LAST_OBJECTIVE, dispatch


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig):
    LAST_OBJECTIVE.clear()
    status = dispatch(cfg)
    if status:
        raise SystemExit(status)
    return LAST_OBJECTIVE.get("value")


if __name__ == "__main__":
    if "--help" in sys.argv[1:] or "-h" in sys.argv[1:]:
        print(project_help())                       # Hydra's config groups follow (conf/config.yaml)
    sys.argv[1:] = expand_aliases(sys.argv[1:])
    refused = command_line_error(sys.argv[1:])
    if refused:
        print(f"invalid configuration: {refused}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_CONFIG)
    main()
