"""The three networks an explorer or planner runs, fresh (seeded) or from a checkpoint."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from models.config import ModelsConfig
from models.coverage_net import CoverageNet
from models.depth_net import DepthNet
from models.occupancy_net import OccupancyNet

NAMES = ("depth", "occupancy", "coverage")


@dataclass
class Networks:
    """depth, occupancy, coverage: the modules; source: where the weights came from."""

    depth: DepthNet
    occupancy: OccupancyNet
    coverage: CoverageNet
    source: str = "fresh"

    @classmethod
    def fresh(cls, config: ModelsConfig, seed: int = 0) -> "Networks":
        """Freshly initialised networks, the same for the same seed."""
        state = torch.random.get_rng_state()
        try:
            torch.manual_seed(seed)
            nets = cls(DepthNet(config.depth), OccupancyNet(config.occupancy),
                       CoverageNet(config.coverage), source=f"fresh (seed {seed})")
        finally:
            torch.random.set_rng_state(state)
        return nets.eval()

    @classmethod
    def load(cls, path: str | Path, config: ModelsConfig) -> "Networks":
        """From a torch file holding a mapping with keys depth, occupancy, coverage (state
        dicts), either at the top level or under "models" (a learner checkpoint)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"weights file not found: {path}")
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if isinstance(blob, dict) and "models" in blob and isinstance(blob["models"], dict):
            blob = blob["models"]
        missing = [name for name in NAMES if not isinstance(blob, dict) or name not in blob]
        if missing:
            raise ValueError(f"weights file {path}: no state dict for {missing} "
                             f"(expected keys {list(NAMES)}, optionally under 'models')")
        nets = cls.fresh(config)
        for name in NAMES:
            try:
                getattr(nets, name).load_state_dict(blob[name])
            except RuntimeError as error:
                raise ValueError(f"weights file {path}: {name} does not match the configured "
                                 f"network: {error}") from error
        nets.source = str(path)
        return nets.eval()

    def state_dicts(self) -> dict:
        return {name: getattr(self, name).state_dict() for name in NAMES}

    def eval(self) -> "Networks":
        for name in NAMES:
            getattr(self, name).eval()
        return self
