"""Learning metrics of the three networks against ground truth: depth error, occupancy
ranking and accuracy, rank correlation of coverage gains.

Pure functions of arrays. They are diagnostics (evaluation/learning_diagnostics.py): what
they measure is logged, never trained on. Every function returns NaN where its quantity is
undefined (no valid pixel, one class only, a constant ranking), so that a caller averages
only what was measured.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata

# The usual accuracy threshold of monocular depth (Eigen et al.): max(p / t, t / p) < 1.25.
DELTA1_RATIO = 1.25


def depth_valid(predicted: np.ndarray, truth: np.ndarray, hit: np.ndarray,
                max_depth: float | None = None) -> np.ndarray:
    """(H, W) bool: pixels where the renderer hit geometry (mask, positive finite truth) no
    farther than max_depth (the sensor range: what an explorer back-projects; None: any),
    and the prediction is defined (finite, positive)."""
    predicted = np.asarray(predicted, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid = (np.asarray(hit, dtype=bool) & np.isfinite(truth) & (truth > 0)
                 & np.isfinite(predicted) & (predicted > 0))
        return valid if max_depth is None else valid & (truth <= max_depth)


def depth_abs_rel(predicted: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> float:
    """Mean of |p - t| / t over the valid pixels (no median scaling: the poses are known,
    so the prediction is metric); NaN when no pixel is valid."""
    valid = np.asarray(valid, dtype=bool)
    if not valid.any():
        return float("nan")
    p = np.asarray(predicted, dtype=np.float64)[valid]
    t = np.asarray(truth, dtype=np.float64)[valid]
    return float(np.mean(np.abs(p - t) / t))


def depth_delta1(predicted: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> float:
    """Fraction of the valid pixels with max(p / t, t / p) < 1.25; NaN when none is valid."""
    valid = np.asarray(valid, dtype=bool)
    if not valid.any():
        return float("nan")
    p = np.asarray(predicted, dtype=np.float64)[valid]
    t = np.asarray(truth, dtype=np.float64)[valid]
    return float(np.mean(np.maximum(p / t, t / p) < DELTA1_RATIO))


def auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve of scores (N,) for boolean labels (N,): the probability that a
    positive outscores a negative, ties counting one half (Mann-Whitney U from average ranks);
    NaN when either class is empty."""
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    labels = np.asarray(labels, dtype=bool).reshape(-1)
    if scores.shape != labels.shape:
        raise ValueError(f"scores {scores.shape} and labels {labels.shape} differ in shape")
    positives = int(labels.sum())
    negatives = len(labels) - positives
    if positives == 0 or negatives == 0:
        return float("nan")
    ranks = rankdata(scores)                 # average ranks: a tie between classes is half a win
    u = ranks[labels].sum() - positives * (positives + 1) / 2.0
    return float(u / (positives * negatives))


def accuracy(scores: np.ndarray, labels: np.ndarray, threshold: float = 0.5) -> float:
    """Fraction of items whose decision score >= threshold equals the label; NaN when empty."""
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    labels = np.asarray(labels, dtype=bool).reshape(-1)
    if scores.shape != labels.shape:
        raise ValueError(f"scores {scores.shape} and labels {labels.shape} differ in shape")
    if len(scores) == 0:
        return float("nan")
    return float(np.mean((scores >= threshold) == labels))


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation of a (N,) and b (N,): the Pearson correlation of their
    average ranks (ties share their mean rank); NaN when N < 2 or either is constant."""
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"the two rankings differ in length: {a.shape} and {b.shape}")
    if len(a) < 2:
        return float("nan")
    ra = rankdata(a) - (len(a) + 1) / 2.0
    rb = rankdata(b) - (len(b) + 1) / 2.0
    norm = np.sqrt(np.sum(ra * ra) * np.sum(rb * rb))
    if norm == 0:
        return float("nan")
    return float(np.sum(ra * rb) / norm)
