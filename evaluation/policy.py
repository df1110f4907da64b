"""The rules the baseline policies decide by (the interface they implement, Policy and
Observation, is macarons_contracts.policy, shared with the learned planner)."""

from __future__ import annotations

import numpy as np


def prefer_unvisited(candidates: np.ndarray, visited: tuple[int, ...]) -> np.ndarray:
    """The candidates not visited yet, or all of them when every one was."""
    fresh = candidates[~np.isin(candidates, np.asarray(visited, dtype=np.int64))]
    return fresh if len(fresh) else candidates


def best_with_ties(candidates: np.ndarray, scores: np.ndarray, visited: tuple[int, ...],
                   rng: np.random.Generator) -> int:
    """The rule every scoring planner decides by (baselines and the learned planner alike):
    only unvisited candidates compete while there is one (REFERENCE: unvisited neighbours
    preferred); the best score wins, ties go to a seeded draw, and when no competitor scores
    above zero the choice is a seeded draw among them, as a random walk would make.

    candidates (C,) and scores (C,) in the same order; scores of visited candidates are
    ignored while an unvisited one exists (a policy may pass only the unvisited ones'). Never
    returning to a visited pose while a fresh one is offered is what keeps a planner whose
    scores have all gone to zero from oscillating between two poses."""
    candidates = np.asarray(candidates, dtype=np.int64)
    scores = np.asarray(scores, dtype=np.float64)
    if candidates.shape != scores.shape:
        raise ValueError(f"{len(candidates)} candidates for {len(scores)} scores")
    fresh = ~np.isin(candidates, np.asarray(visited, dtype=np.int64))
    competing = fresh if fresh.any() else np.ones(len(candidates), dtype=bool)
    pool, pool_scores = candidates[competing], scores[competing]
    if pool_scores.max() > 0:
        pool = pool[pool_scores >= pool_scores.max()]
    return int(rng.choice(pool))
