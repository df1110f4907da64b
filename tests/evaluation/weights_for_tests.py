"""Weights files for the evaluation tests, written the way learner.export_weights writes them
(the repository's own weights file is never needed by a test)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from omegaconf import OmegaConf

from models.config import ModelsConfig
from models.networks import Networks
from models.weights_file import NAMES, half_parameters, write_weights

ROOT = Path(__file__).resolve().parents[2]


def preset(name: str) -> dict:
    return OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/preset/{name}.yaml"), resolve=True)


def write_weights_file(path, models: ModelsConfig, preset_name: str = "tiny", seed: int = 5,
                       track: str = "rgb", metadata_models: dict | None = None,
                       started_from: str | None = None, stages: list | None = None) -> Networks:
    """A weights file of fresh networks seeded `seed`; returns those networks. stages: the
    metadata's record of training stages (macarons_contracts/training_record.py); None: none, as
    files from before the record."""
    nets = Networks.fresh(models, seed)
    parameters = {name: {key for key, _ in getattr(nets, name).named_parameters()} for name in NAMES}
    metadata = {"preset": preset_name, "models": metadata_models or asdict(models), "track": track,
                "trained": {"checkpoint": "test", "updates": {"depth": 1, "occupancy": 2, "coverage": 3},
                            "started_from": started_from}}
    if stages is not None:
        metadata["stages"] = stages
    write_weights(path, half_parameters(nets.state_dicts(), parameters), metadata)
    return nets


def stage_record(track: str, scenes=(), networks=("depth", "occupancy", "coverage")) -> dict:
    """A training stage's record as learner.export_weights writes it (macarons_contracts/training_record.py)."""
    return {"track": track, "task": "train", "networks": list(networks),
            "updates": {name: 3 for name in networks}, "cube_initialisation": True, "started_from": None,
            "scenes": list(scenes), "scenes_from": ["run/metrics/trajectories.csv"]}
