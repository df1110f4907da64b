"""The weights file that ships with the repository (`weights/macarons-<preset>.pt`).

Format `macarons-weights/1`: a torch file readable with ``weights_only=True`` holding
``{"format", "metadata", "models": {"depth", "occupancy", "coverage"}}``. The networks'
parameters are fp16 (the cpu preset's ~3.8 M parameters are ~7.6 MB); buffers (batch-norm
statistics, the depth planes: a few kB) stay as trained, so that nothing derived from the
config is rounded. ``metadata`` is plain data: the preset name, the models config it was
trained with (``dataclasses.asdict(ModelsConfig)``), the training track, what trained it, and
``stages``, where its networks learned (macarons_contracts/training_record.py; absent from older
files, which read as one unrecorded stage).

Written by ``python -m learner.export_weights`` from a learner checkpoint; read by
``Networks.load`` (models/networks.py), which also reads learner checkpoints and bare
{depth, occupancy, coverage} mappings. Here in models/ because the explorers, the learner
(export) and the evaluation (loading) all stand on this room.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping

import torch

from macarons_config.paths import portable_path
from macarons_config.safe_files import make_folder, write_atomic
from models.config import NETWORK_NAMES

FORMAT = "macarons-weights/1"
NAMES = NETWORK_NAMES
# What may live in the repository (the limit); decimal megabytes, the stricter reading.
MAX_BYTES = 10_000_000


class WeightsFileError(ValueError):
    """A weights file cannot be written, read or used; the message names the file."""


def half_parameters(state_dicts: Mapping[str, Mapping[str, torch.Tensor]],
                    parameter_names: Mapping[str, set]) -> dict:
    """Copies of the state dicts with the parameters named in parameter_names[network] in fp16.

    A parameter finite in fp32 but beyond fp16's range (|x| > 65504) is refused: it would load
    as inf and silently break the network."""
    out = {}
    for name in NAMES:
        converted = {}
        for key, tensor in state_dicts[name].items():
            if key in parameter_names[name] and tensor.is_floating_point():
                half = tensor.detach().to(torch.float16).contiguous().clone()
                if bool((torch.isfinite(tensor) & ~torch.isfinite(half)).any()):
                    raise WeightsFileError(f"{name}.{key}: values beyond the fp16 range "
                                           f"(max |x| {float(tensor.abs().max()):.3g} > 65504)")
                converted[key] = half
            else:
                converted[key] = tensor.detach().clone()
        out[name] = converted
    return out


def encode(models: Mapping[str, Mapping[str, torch.Tensor]], metadata: Mapping[str, Any]) -> bytes:
    """The bytes of a weights file."""
    buffer = io.BytesIO()
    torch.save({"format": FORMAT, "metadata": dict(metadata), "models": {n: dict(models[n]) for n in NAMES}},
               buffer)
    return buffer.getvalue()


def write_weights(path: str | Path, models: Mapping, metadata: Mapping[str, Any],
                  max_bytes: int = MAX_BYTES) -> int:
    """Write a weights file atomically; returns its size. Over max_bytes nothing is written."""
    path = Path(path)
    data = encode(models, metadata)
    if len(data) > max_bytes:
        raise WeightsFileError(f"{path}: the weights would take {len(data) / 1e6:.2f} MB, over the "
                               f"{max_bytes / 1e6:.2f} MB limit of a file that ships with the repository "
                               f"(nothing written)")
    # Never through a link, and through a temporary file of a random name (safe_files).
    write_atomic(make_folder(path.parent) / path.name, data, what="a weights file")
    return len(data)


def load_error_reason(error: Exception) -> str:
    """One line saying why torch.load(weights_only=True) refused a file. Torch's own message
    runs to several lines and suggests weights_only=False, which would run whatever code a
    crafted file carries: the files of this project never need it."""
    text = str(error)
    if "WeightsUnpickler error:" in text:
        detail = next((line.strip() for line in text.split("WeightsUnpickler error:", 1)[1].splitlines()
                       if line.strip()), "")
        if detail.startswith("Unsupported global:"):
            name = detail.split("GLOBAL", 1)[-1].split(" was not", 1)[0].strip()
            return (f"it holds {name}, which is neither a tensor nor plain data (a file that would run code "
                    f"when unpickled); refused")
        return f"not a torch file of tensors and plain data ({detail or 'unpickling failed'})"
    if isinstance(error, EOFError):
        return "the file is empty or cut short"
    first = text.strip().splitlines()[0] if text.strip() else type(error).__name__
    return first.split(". ")[0].rstrip(".")


def read_weights(path: str | Path) -> tuple[dict, dict | None]:
    """(state dicts by network, metadata or None) from a weights file, a learner checkpoint
    (state dicts under "models") or a bare {depth, occupancy, coverage} mapping; always
    loaded with weights_only=True (no code runs from the file)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"weights file not found: {path}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for damaged or unsafe files
        raise WeightsFileError(f"weights file {path} cannot be read with weights_only=True: "
                               f"{load_error_reason(error)}") from error
    metadata = None
    if isinstance(blob, dict) and blob.get("format") == FORMAT:
        metadata = blob.get("metadata")
        if not isinstance(metadata, dict):
            raise WeightsFileError(f"weights file {path}: format {FORMAT!r} without a metadata dict")
    if isinstance(blob, dict) and isinstance(blob.get("models"), dict):
        blob = blob["models"]
    missing = [name for name in NAMES if not isinstance(blob, dict) or not isinstance(blob.get(name), dict)]
    if missing:
        raise WeightsFileError(f"weights file {path}: no state dict for {missing} "
                               f"(expected keys {list(NAMES)}, optionally under 'models')")
    return {name: blob[name] for name in NAMES}, metadata


def fit_problems(state_dicts: Mapping[str, Mapping[str, torch.Tensor]],
                 expected: Mapping[str, Mapping[str, torch.Tensor]]) -> list[str]:
    """Keys missing from or unknown to the configured networks, and shapes that differ."""
    problems = []
    for name in NAMES:
        given, wanted = state_dicts[name], expected[name]
        for key in sorted(set(wanted) - set(given)):
            problems.append(f"{name}.{key}: missing from the file (configured shape {list(wanted[key].shape)})")
        for key in sorted(set(given) - set(wanted)):
            problems.append(f"{name}.{key}: in the file (shape {list(given[key].shape)}), "
                            f"not in the configured network")
        for key in sorted(set(given) & set(wanted)):
            if tuple(given[key].shape) != tuple(wanted[key].shape):
                problems.append(f"{name}.{key}: shape {list(given[key].shape)} in the file, "
                                f"{list(wanted[key].shape)} configured")
    return problems


def config_differences(in_file: Any, configured: Any, prefix: str = "models",
                       defaults: Mapping[str, Any] | None = None) -> list[str]:
    """The keys whose values differ between two nested config dicts, as 'key: file X, configured Y'.

    defaults: the same nesting, each key's default value where it has one. A key absent from the
    file but configured to its default is no difference: the file was written before the key
    existed, and a key's default is the behaviour from before it (a new option starts off)."""
    if isinstance(in_file, Mapping) and isinstance(configured, Mapping):
        defaults = defaults if isinstance(defaults, Mapping) else {}
        out = []
        for key in sorted(set(in_file) | set(configured), key=str):
            if key not in in_file:
                if key in defaults and not config_differences(defaults[key], configured[key]):
                    continue
                out.append(f"{prefix}.{key}: absent from the file, configured {configured[key]!r}")
            elif key not in configured:
                out.append(f"{prefix}.{key}: file {in_file[key]!r}, not a configured key")
            else:
                out.extend(config_differences(in_file[key], configured[key], f"{prefix}.{key}", defaults.get(key)))
        return out
    # YAML and asdict may give a list where the other gives a tuple.
    same = (list(in_file) == list(configured) if isinstance(in_file, (list, tuple))
            and isinstance(configured, (list, tuple)) else in_file == configured)
    return [] if same else [f"{prefix}: file {in_file!r}, configured {configured!r}"]


def describe(metadata: Mapping[str, Any] | None) -> str:
    """One line about what trained a weights file (for consoles and reports)."""
    if not metadata:
        return "no metadata (a learner checkpoint or a bare state-dict file)"
    trained = metadata.get("trained") or {}
    updates = trained.get("updates")
    parts = [f"preset {metadata.get('preset')!r}", f"track {metadata.get('track', 'rgb')!r}"]
    if isinstance(updates, dict):
        parts.append("updates " + ", ".join(f"{k} {v}" for k, v in updates.items()))
    if trained.get("run_id"):
        parts.append(f"run {trained['run_id']}")
    if trained.get("checkpoint"):
        parts.append(f"from {portable_path(trained['checkpoint'])}")
    started = trained.get("started_from")
    if isinstance(started, dict):
        parts.append(f"started from {started.get('file')} (sha256 {str(started.get('sha256'))[:12]})")
    elif started:
        parts.append(f"started from {portable_path(started)}")
    parts = [part for part in parts if part]
    return "; ".join(parts)
