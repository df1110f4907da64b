"""Samples-per-insert rate limiting between the explorers and the learner.

The learner owes `replay[name]` updates of network `name` for every NBV step
any explorer commits (inserts summed over explorers). It may update a network
only while it owes updates (it waits for data when ahead); explorers must wait
while the learner lags more than `tolerance` inserts behind on any network.
A network with ratio 0 is frozen: never updated, never makes anyone wait.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping


@dataclass(frozen=True)
class SamplesPerInsert:
    """ratios: network -> updates per insert (>= 0); tolerance: inserts of lag (> 0)."""

    ratios: Mapping[str, int]
    tolerance: float

    def __post_init__(self):
        if any(int(r) < 0 for r in self.ratios.values()):
            raise ValueError(f"replay ratios must be >= 0, got {dict(self.ratios)}")
        if not self.tolerance > 0:
            raise ValueError(f"tolerance must be > 0, got {self.tolerance}")

    @property
    def frozen(self) -> bool:
        return all(int(r) == 0 for r in self.ratios.values())

    def owed(self, name: str, updates: int, inserts: int) -> int:
        """Updates of `name` the learner owes for `inserts` steps having done `updates`."""
        return max(0, int(self.ratios[name]) * int(inserts) - int(updates))

    def next_network(self, updates: Mapping[str, int], inserts: int, exclude=()) -> str | None:
        """The network furthest behind its target (relative to its ratio), or None if none
        is owed an update (the learner waits for data). `exclude`: networks that cannot
        be sampled yet (e.g. no complete depth window in the memory)."""
        best, best_lag = None, 0.0
        for name, ratio in self.ratios.items():
            if ratio <= 0 or name in exclude:
                continue
            lag = self.owed(name, updates.get(name, 0), inserts) / ratio
            if lag > best_lag:
                best, best_lag = name, lag
        return best

    def lag(self, updates: Mapping[str, int], inserts: int) -> float:
        """How many inserts the learner is behind, on its worst network."""
        lags = [self.owed(n, updates.get(n, 0), inserts) / r for n, r in self.ratios.items() if r > 0]
        return max(lags, default=0.0)

    def explorers_may_insert(self, updates: Mapping[str, int], inserts: int) -> bool:
        """False while the learner lags more than `tolerance` inserts behind."""
        return self.frozen or self.lag(updates, inserts) <= self.tolerance
