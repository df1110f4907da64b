"""The one error type for invalid configuration, shared by every room (its readers:
macarons_config/readers.py)."""


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the key."""

    def __init__(self, key: str, problem: str):
        super().__init__(f"config key '{key}': {problem}")
        self.key = key
        self.problem = problem
