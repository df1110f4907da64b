"""Where the networks run (learner.device, explorer.device), and weights as they travel
between processes: CPU tensors, whatever device they were trained or flown on."""

from __future__ import annotations

from collections import OrderedDict

import torch


def resolve_device(spec: str) -> torch.device:
    """The torch device of a checked device key (macarons_config.devices.parse_device): `auto`
    is CUDA when torch sees a GPU in this process, else the CPU. A CUDA device this process
    cannot use is a RuntimeError naming it (the launch layer refuses it before Ray starts)."""
    if spec == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(spec)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise RuntimeError(f"device {spec!r}: torch {torch.__version__} sees no CUDA GPU in this process")
        index = 0 if device.index is None else device.index
        if index >= torch.cuda.device_count():
            raise RuntimeError(f"device {spec!r}: this process sees {torch.cuda.device_count()} CUDA GPU(s)")
    return device


def to_cpu(tree):
    """Tensors of a nested dict / list / tuple as CPU copies (detached), the rest as it is; an
    OrderedDict keeps its class and `_metadata` (what load_state_dict reads the versions from)."""
    if isinstance(tree, torch.Tensor):
        return tree.detach().to("cpu", copy=True)
    if isinstance(tree, dict):
        copied = type(tree)((key, to_cpu(value)) for key, value in tree.items()) \
            if isinstance(tree, OrderedDict) else {key: to_cpu(value) for key, value in tree.items()}
        metadata = getattr(tree, "_metadata", None)
        if metadata is not None:
            copied._metadata = metadata.copy()
        return copied
    if isinstance(tree, (list, tuple)):
        return type(tree)(to_cpu(value) for value in tree)
    return tree


def module_device(module: torch.nn.Module) -> torch.device:
    """The device of a module's first parameter (or buffer); the CPU for one with neither."""
    for tensor in module.parameters():
        return tensor.device
    for tensor in module.buffers():
        return tensor.device
    return torch.device("cpu")


def as_numpy(value):
    """A tensor as a numpy array (brought to the CPU first: a no-op there); anything else as it is."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return value
