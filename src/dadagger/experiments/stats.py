"""The statistics behind every claim of the report: seed-level standard errors, and the one test a
difference must pass to be worded as one (beyond twice the combined seed-level standard error).

Seeds, not evaluation episodes or test tracks, are the independent samples of a sweep: episodes of
one seed share its policy, so an error pooled over them understates the noise between seeds.

Examples:
    >>> round(se([0.0, 1.0, 1.0]), 3)
    0.333
    >>> versus(80.0, 7.6, 57.0, 12.0), versus(80.0, 7.6, 34.0, 15.9)
    ('within the noise of', 'above')
"""

from __future__ import annotations

import math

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
