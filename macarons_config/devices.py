"""The syntax of a device key (`learner.device`, `explorer.device`): `auto`, `cpu`, `cuda` or
`cuda:N`. Checked here, where every room's config reads it, without torch; what `auto` becomes
is decided in the process that runs the networks (models.device.resolve_device)."""

import re

DEVICE_CHOICES = ("auto", "cpu", "cuda", "cuda:N")
_CUDA_INDEX = re.compile(r"cuda:(0|[1-9][0-9]*)")


def parse_device(value, key: str) -> str:
    """The device spelled by `value` (None: "auto"), lower case; ConfigError naming `key` otherwise."""
    from macarons_config.errors import ConfigError

    if value is None:
        return "auto"
    if not isinstance(value, str):
        raise ConfigError(key, f"must be one of {', '.join(DEVICE_CHOICES)}, got {value!r}")
    spelled = value.strip().lower()
    if spelled in ("auto", "cpu", "cuda") or _CUDA_INDEX.fullmatch(spelled):
        return spelled
    raise ConfigError(key, f"must be one of {', '.join(DEVICE_CHOICES)}, got {value!r}")


def cuda_index(device: str) -> int | None:
    """N of `cuda:N`, 0 for `cuda`, None for `cpu` and `auto`."""
    if device == "cuda":
        return 0
    if device.startswith("cuda:"):
        return int(device[5:])
    return None
