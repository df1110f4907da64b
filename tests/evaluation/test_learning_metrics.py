"""The learning metrics against brute force, scipy and constructed cases."""

import itertools

import numpy as np
import pytest
from scipy.stats import spearmanr

from evaluation.learning_metrics import accuracy, auroc, depth_abs_rel, depth_delta1, depth_valid, spearman


def brute_force_auroc(scores, labels):
    """Every (positive, negative) pair: a win counts 1, a tie one half."""
    positives = [s for s, l in zip(scores, labels) if l]
    negatives = [s for s, l in zip(scores, labels) if not l]
    wins = sum(1.0 if p > n else 0.5 if p == n else 0.0 for p, n in itertools.product(positives, negatives))
    return wins / (len(positives) * len(negatives))


@pytest.mark.parametrize("seed", range(5))
def test_auroc_equals_the_pair_count_with_ties(seed):
    rng = np.random.default_rng(seed)
    scores = rng.integers(0, 6, 200) / 5.0            # six levels: many ties within and across classes
    labels = rng.random(200) < 0.3
    assert auroc(scores, labels) == pytest.approx(brute_force_auroc(scores, labels), abs=1e-12)


def test_auroc_of_perfect_reversed_and_one_class_rankings():
    labels = np.array([0, 0, 1, 1], dtype=bool)
    assert auroc([0.1, 0.2, 0.8, 0.9], labels) == 1.0
    assert auroc([0.9, 0.8, 0.2, 0.1], labels) == 0.0
    assert auroc([0.5, 0.5, 0.5, 0.5], labels) == 0.5
    assert np.isnan(auroc([0.1, 0.2], [True, True]))
    with pytest.raises(ValueError, match="shape"):
        auroc([0.1, 0.2], [True])


def test_accuracy_thresholds_at_a_half():
    scores = np.array([0.0, 0.49, 0.5, 0.51, 1.0])
    labels = np.array([False, True, True, False, True])
    # Predicted inside: 0.5, 0.51, 1.0. Right: 0.0 (out), 0.5 (in), 1.0 (in).
    assert accuracy(scores, labels) == pytest.approx(3 / 5)
    assert np.isnan(accuracy([], []))


@pytest.mark.parametrize("seed", range(5))
def test_spearman_matches_scipy_on_ties(seed):
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 4, 25).astype(float)          # heavy ties
    b = a + rng.integers(-2, 3, 25)
    assert spearman(a, b) == pytest.approx(spearmanr(a, b).statistic, abs=1e-12)


def test_spearman_without_ties_is_the_closed_form():
    a = np.array([3.0, 1.0, 4.0, 1.5, 5.0, 9.0, 2.0, 6.0])
    b = np.array([2.0, 7.0, 1.0, 8.0, 2.8, 1.8, 2.9, 0.5])
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    n = len(a)
    assert spearman(a, b) == pytest.approx(1 - 6 * np.sum((ra - rb) ** 2) / (n * (n * n - 1)), abs=1e-12)
    assert spearman(a, 2 * a + 1) == pytest.approx(1.0)
    assert spearman(a, np.exp(-a)) == pytest.approx(-1.0)
    assert np.isnan(spearman(a, np.ones_like(a)))        # a constant ranking says nothing
    assert np.isnan(spearman([1.0], [2.0]))


def test_depth_errors_on_a_constructed_case():
    truth = np.array([[2.0, 4.0, 0.0], [1.0, 10.0, 5.0]])
    hit = np.array([[True, True, False], [True, True, True]])
    predicted = np.array([[2.2, 2.0, 3.0], [1.0, np.nan, 0.0]])
    valid = depth_valid(predicted, truth, hit)
    # Missed pixel (truth 0), undefined prediction (NaN) and an empty prediction (0) are out.
    np.testing.assert_array_equal(valid, [[True, True, False], [True, False, False]])
    # |2.2 - 2| / 2 = 0.1, |2 - 4| / 4 = 0.5, 0: mean 0.2 (no median scaling: 2x too near stays 0.5).
    assert depth_abs_rel(predicted, truth, valid) == pytest.approx(0.2)
    # ratios 1.1, 2.0, 1.0: two of three under 1.25.
    assert depth_delta1(predicted, truth, valid) == pytest.approx(2 / 3)
    nothing = np.zeros_like(valid)
    assert np.isnan(depth_abs_rel(predicted, truth, nothing)) and np.isnan(depth_delta1(predicted, truth, nothing))


def test_scaling_the_prediction_is_not_forgiven():
    truth = np.random.default_rng(0).uniform(1.0, 5.0, (8, 8))
    valid = depth_valid(2 * truth, truth, np.ones((8, 8), bool))
    assert depth_abs_rel(2 * truth, truth, valid) == pytest.approx(1.0)
    assert depth_delta1(2 * truth, truth, valid) == 0.0
    assert depth_abs_rel(truth, truth, valid) == 0.0 and depth_delta1(truth, truth, valid) == 1.0


def test_depth_valid_counts_only_pixels_within_the_sensor_range():
    truth = np.array([[0.5, 1.0, 1.5, 0.0]])
    predicted = np.array([[0.5, 2.0, 3.0, 1.0]])
    hit = np.array([[True, True, True, False]])
    np.testing.assert_array_equal(depth_valid(predicted, truth, hit, max_depth=1.0), [[True, True, False, False]])
    np.testing.assert_array_equal(depth_valid(predicted, truth, hit), [[True, True, True, False]])
    # Within the range: (0 + 1) / 2 abs rel; the pixel beyond it (abs rel 1 too) is not counted.
    assert depth_abs_rel(predicted, truth, depth_valid(predicted, truth, hit, max_depth=1.0)) == 0.5
