"""The typed readers of plain config values, shared by every room's config.py.

Each reader takes a value and its full key (``learner.lr.coverage``), returns the value typed,
and raises ConfigError naming that key and what is wrong. One behaviour everywhere:
- an integer is an int (numpy's too), never a bool, a float (``100.0``) or a string;
- a number is an int or a float, never a bool or a string, and finite (NaN and inf refused);
- a boolean is true or false, never 0 / 1 or "yes";
- bounds are inclusive unless ``low_open`` / ``high_open``.

Section reads one mapping key by key (its unknown keys refused up front), so a room writes
``section.integer("steps", 100, minimum=1)`` and the error says ``explorer.steps``.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any, Callable, Iterable, TypeVar

from macarons_config.errors import ConfigError

T = TypeVar("T")


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


# The default of a key that must be given: reading it when absent raises "is missing".
REQUIRED: Any = _Required()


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


def _check_bounds(value, key: str, low, high, low_open: bool, high_open: bool) -> None:
    if low is not None and (value < low or (low_open and value == low)):
        raise ConfigError(key, f"must be {'>' if low_open else '>='} {low}, got {value}")
    if high is not None and (value > high or (high_open and value == high)):
        raise ConfigError(key, f"must be {'<' if high_open else '<='} {high}, got {value}")


def integer(value, key: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """An int within [minimum, maximum] (either bound may be None)."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ConfigError(key, f"must be an integer, got {value!r}")
    _check_bounds(int(value), key, minimum, maximum, False, False)
    return int(value)


def number(value, key: str, low: float | None = None, high: float | None = None, low_open: bool = False,
           high_open: bool = False) -> float:
    """A finite number as a float, within the bounds (closed unless low_open / high_open)."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ConfigError(key, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(key, f"must be a finite number, got {value!r}")
    _check_bounds(float(value), key, low, high, low_open, high_open)
    return float(value)


def positive(value, key: str) -> float:
    """A finite number > 0 (a float)."""
    return number(value, key, low=0, low_open=True)


def fraction(value, key: str, allow_zero: bool = True) -> float:
    """A number in [0, 1] ((0, 1] without allow_zero)."""
    return number(value, key, low=0, high=1, low_open=not allow_zero)


def boolean(value, key: str) -> bool:
    """True or false."""
    if not isinstance(value, bool):
        raise ConfigError(key, f"must be true or false, got {value!r}")
    return value


def choice(value, key: str, choices: Iterable[str]) -> str:
    """One of `choices`."""
    choices = tuple(choices)
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(key, f"must be one of {', '.join(choices)}, got {value!r}")
    return value


def text(value, key: str, what: str = "a non-empty string") -> str:
    """A non-empty string; `what` says what it names in the message (e.g. "a weights file path")."""
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(key, f"must be {what}, got {value!r}")
    return value


def sequence(value, key: str) -> list:
    """A list (or any iterable that is not a string or a mapping)."""
    if isinstance(value, (str, bytes)) or hasattr(value, "items") or not hasattr(value, "__iter__"):
        raise ConfigError(key, f"expected a list, got {value!r}")
    return list(value)


def integers(value, key: str, minimum: int | None = None) -> tuple[int, ...]:
    """A list of integers (each >= minimum) as a tuple."""
    items = sequence(value, key)
    if any(isinstance(v, bool) or not isinstance(v, Integral) for v in items):
        raise ConfigError(key, f"must be a list of integers, got {value!r}")
    for v in items:
        _check_bounds(int(v), key, minimum, None, False, False)
    return tuple(int(v) for v in items)


def optional(read: Callable[..., T], value, key: str, *args, **kwargs) -> T | None:
    """None as given, anything else through `read` (one of the readers above)."""
    return None if value is None else read(value, key, *args, **kwargs)


class Section:
    """One config section (a mapping; None: empty), read key by key. known: the keys it may hold
    (any other raises, naming it); name: its full key, which prefixes every key read."""

    def __init__(self, values, name: str, known: Iterable[str] | None = None):
        self.name = name
        self.values = section_mapping(values, name)
        if known is not None:
            reject_unknown(self.values, tuple(known), name)

    def key(self, name: str) -> str:
        return f"{self.name}.{name}" if self.name else name

    def __contains__(self, name: str) -> bool:
        return name in self.values

    def get(self, name: str, default=REQUIRED):
        """The raw value; `default` when absent (REQUIRED: absent raises "is missing")."""
        if name in self.values:
            return self.values[name]
        if default is REQUIRED:
            raise ConfigError(self.key(name), "is missing")
        return default

    def read(self, read: Callable[..., T], name: str, default=REQUIRED, **kwargs) -> T:
        """`read` (a reader above) of key `name`; an absent key reads `default`."""
        return read(self.get(name, default), self.key(name), **kwargs)

    def integer(self, name: str, default=REQUIRED, minimum: int | None = None, maximum: int | None = None) -> int:
        return integer(self.get(name, default), self.key(name), minimum, maximum)

    def number(self, name: str, default=REQUIRED, low: float | None = None, high: float | None = None,
               low_open: bool = False, high_open: bool = False) -> float:
        return number(self.get(name, default), self.key(name), low, high, low_open, high_open)

    def boolean(self, name: str, default=REQUIRED) -> bool:
        return boolean(self.get(name, default), self.key(name))

    def choice(self, name: str, choices: Iterable[str], default=REQUIRED) -> str:
        return choice(self.get(name, default), self.key(name), choices)

    def optional(self, read: Callable[..., T], name: str, **kwargs) -> T | None:
        """`read` of key `name`, None when it is absent or null."""
        return optional(read, self.get(name, None), self.key(name), **kwargs)

    def section(self, name: str, known: Iterable[str] | None = None) -> "Section":
        """The sub-section at key `name` (absent: empty)."""
        return Section(self.get(name, None), self.key(name), known)
