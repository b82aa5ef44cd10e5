"""Which scored states go to the expert: pure functions of the scores and an explicit rng.

Each returns the sorted indices of the selected states. Ties are broken at random, never by
time order.
"""

from __future__ import annotations

import math

import numpy as np


def n_selected(alpha: float, n: int) -> int:
    return min(n, math.ceil(alpha * n - 1e-9))


def top_alpha(scores: np.ndarray, alpha: float, rng: np.random.Generator) -> np.ndarray:
    """The ceil(alpha * N) highest scores; equal scores ordered by a random permutation."""
    k = n_selected(alpha, len(scores))
    if np.isnan(scores).any():
        raise ValueError("disagreement scores contain NaN")
    tiebreak = rng.permutation(len(scores))
    order = np.lexsort((tiebreak, -scores))  # primary key: score, descending
    return np.sort(order[:k])


def random_alpha(n: int, alpha: float, rng: np.random.Generator) -> np.ndarray:
    """ceil(alpha * N) states drawn uniformly without replacement."""
    return np.sort(rng.choice(n, size=n_selected(alpha, n), replace=False))


def select_all(n: int) -> np.ndarray:
    return np.arange(n)


def above_threshold(scores: np.ndarray, threshold: float) -> np.ndarray:
    return np.flatnonzero(scores >= threshold)
