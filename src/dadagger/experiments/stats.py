"""The statistics behind every claim of the report: seed-level standard errors, the test a
difference must pass to be worded as one in the reports so far (beyond twice the combined
seed-level standard error, unpaired), and the paired, corrected test of benchmark v2.

Seeds, not evaluation episodes or test tracks, are the independent samples of a sweep: episodes of
one seed share its policy, so an error pooled over them understates the noise between seeds.

The paired test: runs of one seed share their start set (and its fit), so its unit is the
per-seed difference of a measure; its p-value is the paired t-test's (two-sided), and Holm's
step-down method keeps the chance of any false "above" or "below" among a report's comparisons
at ``ALPHA``. An exact sign-flip test would need no normality, but its smallest p-value is
2 / 2**n (0.0625 at 5 seeds, 0.002 at 10): above Holm's first threshold (0.05 / m) once a report
makes more than 25 comparisons, so there it could never find a difference.

Examples:
    >>> round(se([0.0, 1.0, 1.0]), 3)
    0.333
    >>> versus(80.0, 7.6, 57.0, 12.0), versus(80.0, 7.6, 34.0, 15.9)
    ('within the noise of', 'above')
    >>> round(t_two_sided_p(2.262, 9), 3)
    0.05
    >>> holm([0.01, 0.04, 0.03])
    [0.03, 0.06, 0.06]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

NOISE_SE = 2.0  # a difference counts where it exceeds this many combined standard errors
TEST_RULE = (
    "a difference counts only where it exceeds twice the combined seed-level standard "
    "error, 2·sqrt(se_a² + se_b²) (se: sample std over seeds / sqrt(seeds)); otherwise "
    "it is *within the noise*"
)


def se(values: list[float]) -> float | None:
    """Standard error of the mean over seeds: sample std / sqrt(n); None with fewer than 2."""
    xs = [float(v) for v in values if v is not None]
    if len(xs) < 2:
        return None
    mean = sum(xs) / len(xs)
    return math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1) / len(xs))


def binomial_pct(p: float, n: int) -> float:
    """Standard error of a success share ``p`` over ``n`` pooled trials, in %."""
    return 100.0 * math.sqrt(p * (1.0 - p) / n) if n else float("nan")


def noise(se_a: float | None, se_b: float | None) -> float | None:
    """The margin a difference must exceed: ``NOISE_SE`` combined standard errors (None where
    either is unknown)."""
    return None if se_a is None or se_b is None else NOISE_SE * math.hypot(se_a, se_b)


def versus(a: float | None, se_a: float | None, b: float | None, se_b: float | None) -> str:
    """``a`` against ``b``: "above", "below", "within the noise of", or "not comparable with"
    (a value or an error missing, e.g. one seed)."""
    margin = noise(se_a, se_b)
    if a is None or b is None or margin is None:
        return "not comparable with"
    gap = a - b
    return "within the noise of" if abs(gap) <= margin else "above" if gap > 0 else "below"


ALPHA = 0.05  # the family-wise error rate of a report's comparisons
POWER = 0.8  # for the smallest detectable difference


def t_two_sided_p(t: float, dof: int) -> float:
    """P(|T| >= |t|) for Student's t with ``dof`` (a positive integer) degrees of freedom, from
    its closed form for integer degrees of freedom (Abramowitz and Stegun 26.7.3-4)."""
    if dof < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {dof}")
    if math.isinf(t):
        return 0.0
    theta = math.atan(abs(t) / math.sqrt(dof))
    c2, s = math.cos(theta) ** 2, math.sin(theta)
    if dof % 2:  # odd: (2/pi) (theta + sin cos (1 + 2/3 cos^2 + 2*4/(3*5) cos^4 + ...))
        term, total = 1.0, 1.0 if dof > 1 else 0.0
        for k in range(1, (dof - 1) // 2):
            term *= c2 * (2 * k) / (2 * k + 1)
            total += term
        inside = 2 / math.pi * (theta + s * math.cos(theta) * total)
    else:  # even: sin (1 + 1/2 cos^2 + 1*3/(2*4) cos^4 + ...)
        term, total = 1.0, 1.0
        for k in range(1, dof // 2):
            term *= c2 * (2 * k - 1) / (2 * k)
            total += term
        inside = s * total
    return min(1.0, max(0.0, 1.0 - inside))


def t_quantile(q: float, dof: int) -> float:
    """The ``q`` quantile (0.5 < q < 1) of Student's t, by bisection on ``t_two_sided_p``."""
    low, high = 0.0, 1e6
    for _ in range(200):
        mid = (low + high) / 2
        if 1 - t_two_sided_p(mid, dof) / 2 < q:
            low = mid
        else:
            high = mid
    return (low + high) / 2


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (in the order given): reject where <= ``ALPHA``."""
    order = sorted(range(len(pvalues)), key=lambda i: pvalues[i])
    adjusted, running = [0.0] * len(pvalues), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(pvalues) - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted


@dataclass(frozen=True)
class Paired:
    """One comparison, ``a`` minus ``b`` over the seeds both have: ``n`` seeds, the mean and
    standard error of the per-seed differences, the t-test's p-value and, once a report's
    comparisons are known, its Holm-adjusted one."""

    n: int
    mean: float
    se: float
    p: float
    p_holm: float | None = None

    def verdict(self) -> str:
        """above / below (Holm-adjusted p <= ALPHA), or within the noise."""
        p = self.p if self.p_holm is None else self.p_holm
        if self.n < 2 or math.isnan(p) or p > ALPHA:
            return "within the noise"
        return "above" if self.mean > 0 else "below"


def paired(a: dict[int, float], b: dict[int, float]) -> Paired:
    """``a`` against ``b``, each a value per seed, over the seeds both have."""
    seeds = sorted(set(a) & set(b))
    diffs = np.array([a[s] - b[s] for s in seeds], dtype=np.float64)
    n = len(diffs)
    if n < 2:
        return Paired(n, float(diffs.mean()) if n else math.nan, math.nan, math.nan)
    mean, se = float(diffs.mean()), float(diffs.std(ddof=1) / math.sqrt(n))
    if se == 0:
        return Paired(n, mean, 0.0, 1.0 if mean == 0 else 0.0)
    return Paired(n, mean, se, t_two_sided_p(mean / se, n - 1))


def corrected(comparisons: Sequence[Paired]) -> list[Paired]:
    """The comparisons with their Holm-adjusted p-values over the family (those with a p-value);
    the others unchanged."""
    tested = [i for i, c in enumerate(comparisons) if not math.isnan(c.p)]
    adjusted = holm([comparisons[i].p for i in tested])
    out = list(comparisons)
    for i, p in zip(tested, adjusted, strict=True):
        c = comparisons[i]
        out[i] = Paired(c.n, c.mean, c.se, c.p, p)
    return out


def detectable(sd: float, n: int, comparisons: int) -> float:
    """The smallest mean per-seed difference the corrected test finds with probability
    ``POWER``: (t at Holm's first threshold + t at the power) x sd / sqrt(n), for per-seed
    differences of standard deviation ``sd`` over ``n`` seeds and ``comparisons`` in the
    family (the first, strictest, of Holm's thresholds: a bound above the others')."""
    if n < 2:
        return math.inf
    level = ALPHA / max(comparisons, 1)
    return (t_quantile(1 - level / 2, n - 1) + t_quantile(POWER, n - 1)) * sd / math.sqrt(n)
