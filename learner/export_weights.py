"""Export a learner checkpoint as the weights file that ships with the repository.

    python -m learner.export_weights <run>/checkpoints/latest.pt weights/macarons-cpu.pt

Keeps only the three networks' state dicts, parameters in fp16 (models/weights_file.py), and
a metadata dict: the preset name and models config of the run (its config.yaml, beside the
checkpoints/ folder, or --run-config), the training track, and what trained it (checkpoint,
update counts, weights version, seed, the run's replay / scene / budget settings) and the record
of where its networks learned, `stages` (macarons_contracts/training_record.py: the stages of
the file the run started from, then this run's; learner/training_stages.py). Refuses a
checkpoint that does not fit the run's models config and a file over the size limit (10 MB:
nothing is written), then reads the written file back with weights_only=True into the
configured networks, as task=evaluate will.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import asdict
from datetime import datetime, timezone
from pathlib import Path

import yaml

from macarons_config.errors import ConfigError
from macarons_config.paths import portable_path
from learner.checkpoint import CheckpointError, load_checkpoint
from learner.training_stages import StagesError, checkpoint_stages
from models.weights_file import (MAX_BYTES, NAMES, WeightsFileError, fit_problems, half_parameters,
                                 write_weights)

# The run settings recorded as "what trained it" (the rest of config.yaml is the models config,
# recorded whole, or does not shape the weights).
RUN_KEYS = ("task_name", "preset_name", "track", "seed", "workers", "replay", "budget", "scene", "margin")


class ExportError(ValueError):
    """The export cannot be done; the message names the file and what is wrong."""


def run_config(checkpoint: Path, given: str | Path | None) -> tuple[Path, dict]:
    """The run's composed config (config.yaml beside checkpoints/, unless given), as the plain
    dict the launch layer saved there (resolved: plain YAML, read without Hydra)."""
    path = Path(given) if given is not None else checkpoint.resolve().parent.parent / "config.yaml"
    if not path.is_file():
        raise ExportError(f"{path}: no run config there; pass --run-config <the run's config.yaml> "
                          f"(it gives the preset and models config the checkpoint was trained with)")
    try:
        plain = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ExportError(f"{path}: not a readable run config ({error})") from error
    if not isinstance(plain, dict):
        raise ExportError(f"{path}: a run config is a mapping, got {type(plain).__name__}")
    return path, plain


def portable_values(value):
    """A config subtree with every string that names a path inside the repository made relative
    to it (macarons_config.paths); other values unchanged."""
    if isinstance(value, dict):
        return {k: portable_values(v) for k, v in value.items()}
    if isinstance(value, list):
        return [portable_values(v) for v in value]
    if isinstance(value, str) and value.startswith("/"):
        return portable_path(value)
    return value


def run_command(run_dir: Path) -> str | None:
    """`python launch.py <the run's overrides>` (its overrides.yaml, paths made portable), or
    None when the folder keeps no overrides."""
    saved = run_dir / "overrides.yaml"
    if not saved.is_file():
        return None
    try:
        overrides = yaml.safe_load(saved.read_text()) or []
    except (OSError, yaml.YAMLError):
        return None
    portable = []
    for line in overrides:
        key, sep, value = str(line).partition("=")
        portable.append(f"{key}{sep}{portable_values(value) if sep else ''}" if sep else key)
    return shlex.join(["python", "launch.py", *portable])


def export(checkpoint: str | Path, output: str | Path, config_path: str | Path | None = None,
           max_bytes: int = MAX_BYTES, started_from: str | Path | None = None,
           memory_run_config: str | Path | None = None) -> dict:
    """Write the weights file; returns {"path", "bytes", "parameters", "metadata"}. started_from:
    where the file the run started from is now (default: the checkpoint's started_from);
    memory_run_config: for a task=replay run, the config.yaml of the run that wrote its memory
    (default: beside memory.url)."""
    from macarons_contracts.tracks import parse_track
    from models.config import ModelsConfig
    from models.networks import Networks

    checkpoint = Path(checkpoint)
    try:
        state = load_checkpoint(checkpoint)
    except CheckpointError as error:
        raise ExportError(str(error)) from error
    config_file, plain = run_config(checkpoint, config_path)
    try:
        models = ModelsConfig.from_cfg(plain)
        run_track = parse_track(plain.get("track"))
    except ConfigError as error:
        raise ExportError(f"{config_file}: {error}") from error
    # Checkpoints written before tracks existed were all RGB-only.
    track = state.get("track", "rgb")
    if track != run_track:
        raise ExportError(f"{checkpoint} was trained in track {track!r} but {config_file} says {run_track!r}: "
                          f"is it that run's config?")
    preset = plain.get("preset_name")
    fresh = Networks.fresh(models)
    problems = fit_problems(state["models"], fresh.state_dicts())
    if problems:
        raise ExportError(f"{checkpoint} does not fit the models config of {config_file} (preset {preset!r}):\n  "
                          + "\n  ".join(problems[:12]))
    parameters = {name: {key for key, _ in getattr(fresh, name).named_parameters()} for name in NAMES}
    try:
        halves = half_parameters(state["models"], parameters)
    except WeightsFileError as error:
        raise ExportError(f"{checkpoint}: {error}") from error
    try:
        stages = checkpoint_stages(state, plain, config_file, parameters, started_from, memory_run_config)
    except StagesError as error:
        raise ExportError(str(error)) from error
    metadata = {
        "preset": preset,
        "models": asdict(models),
        "track": track,
        # No absolute path: a file that ships names no folder of the machine it was made on
        # (tests/system/test_no_machine_paths.py). The run is named by its folder's name, its
        # command by its overrides, the file it started from by its name and sha256.
        "trained": {
            "run_id": config_file.resolve().parent.name,
            "checkpoint": checkpoint.name,
            "command": run_command(config_file.resolve().parent),
            "updates": {k: int(v) for k, v in state["updates"].items()},
            "version": int(state["version"]),
            "initialised": bool(state["initialised"]),
            "seed": int(state["seed"]),
            # The weights file the run started from (learner.initial_weights), None: fresh.
            "started_from": None if state.get("started_from") is None else {
                "file": Path(state["started_from"]).name, "sha256": state.get("started_from_sha256")},
            "run": portable_values({key: plain[key] for key in RUN_KEYS if key in plain}),
        },
        "stages": [stage.as_record() for stage in stages],
        "exported_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "dtype": "parameters float16, buffers as trained",
    }
    try:
        size = write_weights(output, halves, metadata, max_bytes)
    except WeightsFileError as error:
        raise ExportError(str(error)) from error
    # What task=evaluate will do with the file: weights_only load, fit check, fp32 networks.
    Networks.load(output, models, preset)
    count = sum(int(t.numel()) for name in NAMES for k, t in halves[name].items() if k in parameters[name])
    return {"path": str(output), "bytes": size, "parameters": count, "metadata": metadata}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m learner.export_weights", description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", help="a learner checkpoint (<run>/checkpoints/latest.pt)")
    parser.add_argument("output", help="the weights file to write (weights/macarons-<preset>.pt)")
    parser.add_argument("--run-config", default=None,
                        help="the run's config.yaml (default: beside the checkpoint's checkpoints/ folder)")
    parser.add_argument("--max-mb", type=float, default=MAX_BYTES / 1e6,
                        help="size limit in MB (default: %(default)s)")
    parser.add_argument("--started-from", default=None,
                        help="where the weights file the run started from (learner.initial_weights) is now, if it "
                             "moved; its stages come first (default: the path the checkpoint recorded)")
    parser.add_argument("--memory-run-config", default=None,
                        help="task=replay: the config.yaml of the run that wrote the replayed memory (its scenes are "
                             "the ones the weights learned from; default: beside memory.url)")
    args = parser.parse_args(argv)
    try:
        done = export(args.checkpoint, args.output, args.run_config, int(args.max_mb * 1e6),
                      args.started_from, args.memory_run_config)
    except ExportError as error:
        print(f"export_weights: {error}", file=sys.stderr)
        return 2
    meta = done["metadata"]
    print(f"wrote {done['path']}: {done['bytes'] / 1e6:.2f} MB, {done['parameters']:,} parameters in fp16; "
          f"preset {meta['preset']!r}, track {meta['track']!r}, updates {meta['trained']['updates']}, "
          f"weights version {meta['trained']['version']}")
    from macarons_contracts.training_record import stages_of

    stages = stages_of(meta, done["path"])
    for number, stage in enumerate(stages, 1):
        print(f"  stage {number} of {len(stages)}: {stage.describe()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
