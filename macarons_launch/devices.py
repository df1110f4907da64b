"""The run's devices and what its actors ask Ray for, checked before Ray starts: a `cuda`
device key on a machine whose torch sees no GPU is refused naming the key (exit status 2), and
each actor's request (num_gpus: `ray.<who>_gpus` or an automatic share; custom resources:
`ray.<who>_resources`, e.g. to pin explorers to the nodes that offer them) is read here."""

from __future__ import annotations

import math

from macarons_config.devices import cuda_index
from macarons_config.errors import ConfigError


def check_device(key: str, device: str) -> None:
    """Refuse a CUDA device (`cuda`, `cuda:N`) this machine's torch cannot use."""
    index = cuda_index(device)
    if index is None:
        return
    import torch

    if not torch.cuda.is_available():
        raise ConfigError(key, f"is {device!r}, but torch {torch.__version__} sees no CUDA GPU here "
                               f"(torch.cuda.is_available() is False): use auto or cpu, or install a CUDA build "
                               f"of torch (docs/system.md, Scaling out); a run joining a cluster whose GPUs are on "
                               f"other nodes asks for them with ray.explorer_gpus / ray.learner_gpus")
    if index >= torch.cuda.device_count():
        raise ConfigError(key, f"is {device!r}, but torch sees {torch.cuda.device_count()} CUDA GPU(s) here")


def visible_gpus() -> int:
    """CUDA GPUs torch sees in this process (0 without CUDA)."""
    import torch

    return torch.cuda.device_count() if torch.cuda.is_available() else 0


def gpu_share(device: str, given, actors: int, gpus: int, key: str) -> float:
    """num_gpus of one of `actors` actors on `device`: `given` (ray.<who>_gpus: a fraction in
    [0, 1] or a whole number) when set, else automatic: 0 on the CPU (`cpu`, or `auto` without
    a GPU), else an equal share that packs the actors onto the `gpus` GPUs (1 / ceil(actors /
    gpus): 4 explorers and a learner on one GPU get 0.2 each, on 8 GPUs 1 each)."""
    if given is not None:
        if isinstance(given, bool) or not isinstance(given, (int, float)) or not math.isfinite(given) or given < 0 \
                or (given > 1 and float(given) != int(given)):
            raise ConfigError(key, f"must be null (automatic), a fraction in [0, 1] or a whole number of GPUs, "
                                   f"got {given!r}")
        return float(given)
    if device == "cpu" or gpus <= 0:
        return 0.0
    return 1.0 / math.ceil(actors / gpus)


def resources(given, key: str) -> dict[str, float]:
    """ray.<who>_resources: custom Ray resources one actor asks for ({} when null), e.g.
    {explorer_node: 1} to place it on the nodes started with --resources='{"explorer_node": N}'."""
    if given is None:
        return {}
    if not isinstance(given, dict):
        raise ConfigError(key, f"must be null or a mapping of resource name to amount, got {given!r}")
    out = {}
    for name, amount in given.items():
        if not isinstance(name, str) or not name or name in ("CPU", "GPU", "memory"):
            raise ConfigError(f"{key}.{name}", "must be a custom resource name (CPU and GPU are set elsewhere)")
        if isinstance(amount, bool) or not isinstance(amount, (int, float)) or not math.isfinite(amount) \
                or amount <= 0:
            raise ConfigError(f"{key}.{name}", f"must be a number > 0, got {amount!r}")
        out[name] = float(amount)
    return out


def placement(who: str, device: str, section: dict, actors: int, joined: bool) -> dict:
    """What one `who` ("explorer" or "learner") actor asks Ray for: {"num_gpus", "resources"}.
    A CUDA device is checked on this machine unless the run joins a cluster (`joined`) and asks
    for GPUs explicitly: there the actors' nodes have them, not necessarily the driver's."""
    given = section.get(f"{who}_gpus")
    if not (joined and given):
        check_device(f"{who}.device", device)
    share = gpu_share(device, given, actors, visible_gpus(), f"ray.{who}_gpus")
    return {"num_gpus": share, "resources": resources(section.get(f"{who}_resources"), f"ray.{who}_resources")}
