"""Entry point: compose the Hydra config and dispatch the task."""

import hydra
from omegaconf import DictConfig


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> None:
    raise SystemExit(f"task {cfg.task_name!r} is not available yet")


if __name__ == "__main__":
    main()
