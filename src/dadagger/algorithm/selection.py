"""Which scored states go to the expert: pure functions of the scores and an explicit rng.

Each returns the indices of the selected states, most wanted first (the order a label budget
truncates in); the loop stores them in time order. Ties are broken at random, never by time order.
"""

from __future__ import annotations

import itertools
import math

import numpy as np


def n_selected(alpha: float, n: int) -> int:
    return min(n, math.ceil(alpha * n - 1e-9))


def top_alpha(scores: np.ndarray, alpha: float, rng: np.random.Generator) -> np.ndarray:
    """The ceil(alpha * N) highest scores, highest first; equal scores ordered by a random
    permutation."""
    k = n_selected(alpha, len(scores))
    if np.isnan(scores).any():
        raise ValueError("disagreement scores contain NaN")
    tiebreak = rng.permutation(len(scores))
    order = np.lexsort((tiebreak, -scores))  # primary key: score, descending
    return order[:k]


def random_alpha(n: int, alpha: float, rng: np.random.Generator) -> np.ndarray:
    """ceil(alpha * N) states drawn uniformly without replacement, in the order drawn."""
    return rng.choice(n, size=n_selected(alpha, n), replace=False)


def select_all(n: int) -> np.ndarray:
    return np.arange(n)


def above_threshold(scores: np.ndarray, threshold: float) -> np.ndarray:
    return np.flatnonzero(scores >= threshold)


def time_sliced_top(scores: np.ndarray, alpha: float, rng: np.random.Generator) -> np.ndarray:
    """The highest score in each of ceil(alpha * N) equal time slices of the roll-out, so the
    budget spreads over time instead of one cluster of near-duplicate consecutive states."""
    k = n_selected(alpha, len(scores))
    if np.isnan(scores).any():
        raise ValueError("disagreement scores contain NaN")
    edges = np.linspace(0, len(scores), k + 1).round().astype(int)
    picks = [
        start + top_alpha(scores[start:stop], 1.0 / (stop - start), rng)[0]
        for start, stop in itertools.pairwise(edges)
        if stop > start
    ]
    return _by_score(np.array(picks, dtype=int), scores)


def weighted_k_center(
    features: np.ndarray,
    weights: np.ndarray,
    k: int,
    rng: np.random.Generator,
    anchors: np.ndarray | None = None,
) -> np.ndarray:
    """Greedy k-center with each state's distance scaled by its weight: the first pick is the
    heaviest state, each next one maximises ``weight * distance to the nearest pick (or anchor)``.
    Returns indices in pick order. ``features (N, F)``, ``weights (N,) >= 0``.

    Examples:
        >>> f = np.array([[0.0], [0.1], [5.0], [5.1]])
        >>> picks = weighted_k_center(f, np.ones(4), 2, np.random.default_rng(0))
        >>> sorted(picks.tolist()) in ([0, 2], [0, 3], [1, 2], [1, 3])
        True
    """
    n = len(features)
    k = min(k, n)
    if k == 0:
        return np.zeros(0, dtype=int)
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.max() if w.max() > 0 else np.ones(n)
    w = w + 1e-6  # a zero weight still breaks ties by distance
    tiebreak = rng.permutation(n) * 1e-12
    nearest = np.full(n, np.inf)
    if anchors is not None and len(anchors):
        nearest = nearest_distance(features, anchors)
    picks = []
    gain = w * np.where(np.isinf(nearest), 1.0, nearest) + tiebreak
    for _ in range(k):
        j = int(np.argmax(gain))
        picks.append(j)
        nearest = np.minimum(nearest, np.linalg.norm(features - features[j], axis=1))
        gain = w * nearest + tiebreak
        gain[picks] = -np.inf
    return np.array(picks, dtype=int)


def nearest_distance(queries: np.ndarray, points: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Euclidean distance of each query ``(N, F)`` to its nearest point ``(L, F)``; inf if
    L == 0."""
    if len(points) == 0:
        return np.full(len(queries), np.inf)
    q, p = queries.astype(np.float64), points.astype(np.float64)
    p_sq = (p * p).sum(axis=1)
    out = np.empty(len(q))
    for start in range(0, len(q), chunk):
        block = q[start : start + chunk]
        d2 = (block * block).sum(axis=1)[:, None] - 2 * block @ p.T + p_sq[None, :]
        out[start : start + chunk] = np.sqrt(np.maximum(d2.min(axis=1), 0.0))
    return out


def nearest_mean(
    queries: np.ndarray, points: np.ndarray, values: np.ndarray, k: int, chunk: int = 1024
) -> np.ndarray:
    """For each query ``(N, F)``, the mean of ``values (L,)`` at its ``k`` nearest points
    ``(L, F)`` (Euclidean; all L where L <= k): a k-nearest-neighbour regression.

    Examples:
        >>> points = np.array([[0.0], [1.0], [10.0], [11.0]])
        >>> nearest_mean(np.array([[0.2], [10.4]]), points, np.array([1.0, 3.0, 5.0, 7.0]), 2)
        array([2., 6.])
    """
    k = min(k, len(points))
    if k == 0:
        raise ValueError("nearest_mean needs at least one point")
    q, p = queries.astype(np.float64), points.astype(np.float64)
    v = np.asarray(values, np.float64)
    p_sq = (p * p).sum(axis=1)
    out = np.empty(len(q))
    for start in range(0, len(q), chunk):
        block = q[start : start + chunk]
        d2 = (block * block).sum(axis=1)[:, None] - 2 * block @ p.T + p_sq[None, :]
        nearest = np.argpartition(d2, k - 1, axis=1)[:, :k]
        out[start : start + chunk] = v[nearest].mean(axis=1)
    return out


def steps_to_end(episode: np.ndarray) -> np.ndarray:
    """For states in time order within episodes (``episode (N,)`` ascending), how many steps
    each is before its episode's last state (0 for the last).

    Examples:
        >>> steps_to_end(np.array([0, 0, 0, 1, 1])).tolist()
        [2, 1, 0, 1, 0]
    """
    episode = np.asarray(episode)
    last = np.searchsorted(episode, episode, side="right") - 1
    return last - np.arange(len(episode))


def quantile_threshold(history: np.ndarray, current: np.ndarray, rate: float) -> float:
    """ThriftyDAgger's calibration: the (1 - rate) quantile of every score seen so far (earlier
    iterations' visited states and this roll-out's), so the query rate tracks ``rate`` while the
    learner is as uncertain as before and falls as it becomes confident."""
    seen = np.concatenate([history, current])
    return float(np.quantile(seen, 1.0 - rate, method="higher")) if len(seen) else np.inf


def rank_fraction(values: np.ndarray) -> np.ndarray:
    """Each value's rank among ``values`` scaled to (0, 1]; ties share their mean rank.

    Examples:
        >>> rank_fraction(np.array([3.0, 1.0, 3.0, 2.0])).tolist()
        [0.875, 0.25, 0.875, 0.5]
    """
    _, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])  # 0-based rank of each value's first copy
    mean_rank = first + (counts + 1) / 2.0
    return mean_rank[inverse] / max(len(values), 1)


def _by_score(indices: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """``indices`` ordered by descending score (stable), the order a budget truncates in."""
    return indices[np.argsort(-scores[indices], kind="stable")]
