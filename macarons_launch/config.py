"""Hydra's side of a launch: where the project's config lives, the composed config as a plain
dict, the job's run folder and the command line's overrides. The rooms never read Hydra (nor
import omegaconf, tests/test_room_imports.py): they get the plain dict (their from_cfg /
from_dict)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

# The repository (launch.py, conf/, weights/) and its Hydra config folder.
ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"


def plain_config(node, resolve: bool = True):
    """A Hydra/OmegaConf config as plain dicts and lists (interpolations resolved unless not
    `resolve`); anything else as given. The one converter: every room gets what it returns."""
    return OmegaConf.to_container(node, resolve=resolve) if OmegaConf.is_config(node) else node


def run_dir_of(cfg: DictConfig) -> Path:
    """``run_dir`` when set, else Hydra's output folder for this job."""
    if cfg.get("run_dir"):
        return Path(str(cfg.run_dir)).expanduser().resolve()
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def command_overrides() -> list[str] | None:
    """The command line's overrides when Hydra launched this job (None otherwise)."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return None
    return [str(line) for line in HydraConfig.get().overrides.task]
