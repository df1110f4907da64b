"""The one error type for invalid configuration, shared by every room."""


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the key."""

    def __init__(self, key: str, problem: str):
        super().__init__(f"config key '{key}': {problem}")
        self.key = key
        self.problem = problem


def section_mapping(value, key: str) -> dict:
    """A config section as a plain dict ({} when absent); anything else names `key`."""
    if value is None:
        return {}
    if hasattr(value, "items"):
        return {str(k): v for k, v in value.items()}
    raise ConfigError(key, f"expected a mapping, got {value!r}")


def reject_unknown(given, allowed, key: str) -> None:
    """A misspelt key fails loudly, named with its section (`key`), instead of being ignored."""
    extra = sorted(set(given) - set(allowed))
    if extra:
        raise ConfigError(f"{key}.{extra[0]}" if key else extra[0],
                          f"unknown key (known: {', '.join(sorted(allowed))})")
