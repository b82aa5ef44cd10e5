import math

import numpy as np
import pytest

from dadagger.algorithm import selection


@pytest.mark.parametrize("n, alpha", [(10, 0.1), (7, 0.5), (100, 0.33), (3, 1.0), (1, 0.01)])
def test_top_alpha_picks_ceil_alpha_n_highest(n, alpha):
    rng = np.random.default_rng(0)
    scores = rng.normal(size=n)
    picked = selection.top_alpha(scores, alpha, rng)
    k = math.ceil(alpha * n)
    assert len(picked) == k
    assert set(picked) == set(np.argsort(-scores)[:k])


def test_top_alpha_breaks_ties_at_random_not_by_time():
    scores = np.zeros(100)
    first_picks = [selection.top_alpha(scores, 0.1, np.random.default_rng(s)) for s in range(200)]
    counts = np.bincount(np.concatenate(first_picks), minlength=100)
    assert not all((p == np.arange(10)).all() for p in first_picks)
    # each state is picked with probability 0.1: 200 draws -> about 20 each
    assert counts.min() > 4 and counts.max() < 45


def test_random_alpha_is_uniform_over_states():
    n, alpha, draws = 50, 0.2, 2000
    counts = np.zeros(n)
    for s in range(draws):
        picked = selection.random_alpha(n, alpha, np.random.default_rng(s))
        assert len(picked) == 10 and len(set(picked)) == 10
        counts[picked] += 1
    expected = draws * alpha
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 100  # 49 dof: the 0.9999 quantile is about 95
    assert counts[:10].mean() < expected * 1.2  # not the first frames


def test_select_all_and_threshold():
    assert (selection.select_all(4) == np.arange(4)).all()
    assert (selection.above_threshold(np.array([0.1, 0.5, 0.3]), 0.3) == [1, 2]).all()


def test_top_alpha_refuses_nan_scores():
    with pytest.raises(ValueError, match="NaN"):
        selection.top_alpha(np.array([0.0, np.nan]), 0.5, np.random.default_rng(0))
