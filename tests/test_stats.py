"""The paired, corrected test of benchmark v2: its p-values are Student's, its false-positive
rate is what it says, and the smallest detectable difference is detected as often as stated."""

import math

import numpy as np
import pytest

from dadagger.experiments import stats


@pytest.mark.parametrize(
    ("t", "dof", "p"),
    # two-sided critical values of Student's t from the standard tables
    [(12.706, 1, 0.05), (4.303, 2, 0.05), (2.776, 4, 0.05), (2.262, 9, 0.05), (3.250, 9, 0.01),
     (1.833, 9, 0.10), (2.086, 20, 0.05), (0.0, 5, 1.0), (-2.262, 9, 0.05)],
)  # fmt: skip
def test_p_values_are_students(t, dof, p):
    assert stats.t_two_sided_p(t, dof) == pytest.approx(p, abs=2e-4)


def test_quantiles_invert_the_p_values():
    assert stats.t_quantile(0.975, 9) == pytest.approx(2.262, abs=1e-3)
    assert stats.t_quantile(0.8, 9) == pytest.approx(0.883, abs=1e-3)


def test_holm_steps_down_and_keeps_the_order_given():
    assert stats.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert stats.holm([0.5, 0.001]) == pytest.approx([0.5, 0.002])


def _families(rng, shift: float, families: int, comparisons: int, seeds: int) -> np.ndarray:
    """Verdicts (bool: a difference found) of ``families`` x ``comparisons`` corrected tests on
    per-seed differences N(shift, 1)."""
    found = np.zeros((families, comparisons), bool)
    for f in range(families):
        diffs = rng.normal(shift, 1.0, size=(comparisons, seeds))
        tests = [stats.paired(dict(enumerate(d)), dict.fromkeys(range(seeds), 0.0)) for d in diffs]
        found[f] = [c.verdict() != "within the noise" for c in stats.corrected(tests)]
    return found


def test_the_corrected_test_keeps_a_reports_false_positive_rate_at_alpha():
    rng = np.random.default_rng(0)
    found = _families(rng, 0.0, families=600, comparisons=20, seeds=10)
    any_false = found.any(axis=1).mean()  # 600 families: s.e. of a 5% rate ~0.9%
    assert any_false <= stats.ALPHA + 0.025
    single = [
        stats.paired(dict(enumerate(rng.normal(size=10))), dict.fromkeys(range(10), 0.0)).p
        for _ in range(4000)
    ]
    assert np.mean(np.array(single) <= 0.05) == pytest.approx(0.05, abs=0.012)  # uncorrected


def test_the_smallest_detectable_difference_is_found_as_often_as_stated():
    rng = np.random.default_rng(1)
    shift = stats.detectable(sd=1.0, n=10, comparisons=20)
    level = stats.ALPHA / 20
    hits = [
        stats.paired(dict(enumerate(rng.normal(shift, 1.0, 10))), dict.fromkeys(range(10), 0.0)).p
        <= level
        for _ in range(3000)
    ]
    assert np.mean(hits) == pytest.approx(stats.POWER, abs=0.04)
    assert stats.detectable(1.0, 5, 20) > shift > stats.detectable(1.0, 20, 20)


def test_pairs_are_the_seeds_both_sides_have():
    a, b = {0: 1.0, 1: 2.0, 2: 3.0, 7: 100.0}, {0: 0.0, 1: 1.0, 2: 2.5, 9: -100.0}
    c = stats.paired(a, b)
    assert (c.n, c.mean) == (3, pytest.approx(5 / 6))
    assert stats.paired({0: 1.0}, {0: 0.0}).verdict() == "within the noise"  # one seed: no test
    assert math.isnan(stats.paired({0: 1.0}, {1: 0.0}).mean)
    up = stats.paired({s: 1.0 + 0.01 * s for s in range(6)}, dict.fromkeys(range(6), 0.0))
    assert up.verdict() == "above" and up.p < 1e-6
    down = stats.corrected(
        [stats.paired(dict.fromkeys(range(6), 0.0), {s: 1.0 + 0.01 * s for s in range(6)})]
    )
    assert down[0].verdict() == "below" and down[0].p_holm == down[0].p
