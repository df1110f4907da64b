"""The three networks an explorer, the learner or a planner runs, fresh (seeded) or from a
weights file or checkpoint."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from .config import NETWORK_NAMES, ModelsConfig
from .coverage_net import CoverageNet
from .depth_net import DepthNet
from .occupancy_net import OccupancyNet

NAMES = NETWORK_NAMES


@dataclass
class Networks:
    """depth, occupancy, coverage: the modules; source: where the weights came from; metadata:
    what a weights file says trained them (None: fresh, or a file without metadata)."""

    depth: DepthNet
    occupancy: OccupancyNet
    coverage: CoverageNet
    source: str = "fresh"
    metadata: dict | None = None

    @classmethod
    def fresh(cls, config: ModelsConfig, seed: int = 0) -> "Networks":
        """Freshly initialised networks, the same for the same seed."""
        state = torch.random.get_rng_state()
        try:
            # One seed per network: a change to one architecture leaves the others' weights as they were.
            built = []
            for offset, (make, section) in enumerate(((DepthNet, config.depth), (OccupancyNet, config.occupancy),
                                                      (CoverageNet, config.coverage))):
                torch.manual_seed(seed * 3 + offset)
                built.append(make(section))
            nets = cls(*built, source=f"fresh (seed {seed})")
        finally:
            torch.random.set_rng_state(state)
        return nets.eval()

    @classmethod
    def load(cls, path: str | Path, config: ModelsConfig, preset: str | None = None) -> "Networks":
        """From a weights file (models/weights_file.py: fp16 parameters and metadata), a learner
        checkpoint or a bare {depth, occupancy, coverage} mapping, read with weights_only=True.

        A file that does not fit `config` is refused with the file named and every mismatch
        listed: state-dict keys and shapes, and, for a weights file, the models config it was
        trained with (a config that differs in a value that keeps the shapes, such as d_min or
        tau, would still give a different network). `preset` names the configured preset in
        the message."""
        from dataclasses import asdict

        from .config import config_defaults, without_loss_only_keys
        from .weights_file import WeightsFileError, config_differences, fit_problems, read_weights

        path = Path(path)
        state_dicts, metadata = read_weights(path)
        nets = cls.fresh(config)
        shapes = fit_problems(state_dicts, nets.state_dicts())
        settings = [] if metadata is None else config_differences(
            without_loss_only_keys(metadata.get("models")), without_loss_only_keys(asdict(config)),
            defaults=config_defaults(config))
        if shapes or settings:
            # One line (a launch prints it and exits 2): the first differences of each kind.
            parts = []
            for title, problems in (("models config", settings), ("state dicts", shapes)):
                if problems:
                    more = f"; and {len(problems) - 8} more" if len(problems) > 8 else ""
                    parts.append(f"{title}: {len(problems)} difference(s): " + "; ".join(problems[:8]) + more)
            trained_for = "" if metadata is None else f" (trained for preset {metadata.get('preset')!r})"
            configured = f"the configured preset {preset!r}" if preset else "the configured models"
            raise WeightsFileError(f"weights file {path}{trained_for} does not fit {configured}: "
                                   + " | ".join(parts))
        for name in NAMES:
            # load_state_dict copies into the fp32 parameters, so fp16 files come back as fp32.
            getattr(nets, name).load_state_dict(state_dicts[name])
        nets.source = str(path)
        nets.metadata = metadata
        return nets.eval()

    def state_dicts(self) -> dict:
        return {name: getattr(self, name).state_dict() for name in NAMES}

    def to(self, device) -> "Networks":
        """The three networks moved to `device` (in place; a no-op on their own device)."""
        for name in NAMES:
            getattr(self, name).to(device)
        return self

    @property
    def device(self) -> torch.device:
        """Where the networks are (they move together, Networks.to)."""
        from .device import module_device

        return module_device(self.occupancy)

    def eval(self) -> "Networks":
        for name in NAMES:
            getattr(self, name).eval()
        return self
