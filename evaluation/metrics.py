"""AUC of a coverage curve and summaries over trajectories."""

from __future__ import annotations

import numpy as np


def auc(coverage: np.ndarray) -> float:
    """Area under a coverage curve: the mean of its values.

    For a 100-step trajectory the curve holds the coverage after each of the
    101 poses (start included), as in the paper's protocol; every value must
    lie in [0, 1].
    """
    curve = np.asarray(coverage, dtype=np.float64)
    if curve.ndim != 1 or len(curve) == 0:
        raise ValueError(f"a coverage curve is a non-empty 1-D array, got shape {curve.shape}")
    if not np.all(np.isfinite(curve)) or curve.min() < 0 or curve.max() > 1:
        raise ValueError("coverage values must be finite and lie in [0, 1]")
    return float(curve.mean())


def mean_std(values) -> tuple[float, float]:
    """Mean and population standard deviation (0 for a single value)."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 0:
        raise ValueError("no values to summarise")
    return float(values.mean()), float(values.std())
