"""Query rules as objects: what each needs (disagreement scores, alpha, a threshold) and which
visited states it sends to the expert. The loop, config checks, sweeps and reports ask the rule.

A rule is any object with ``name``, ``description``, ``keys`` (the selection keys it reads, of
:data:`SELECTION_KEYS`), ``needs_scores`` and ``select(scores, context, rng) -> indices`` (most
wanted first). Built-ins are in :data:`RULES`; ``--method package.module:attr`` or
``--method path/to/file.py:attr`` loads a user's rule (an instance, or a class built with no
arguments).

Examples:
    >>> rule = get("dadagger")
    >>> rule.needs_scores, rule.keys
    (True, ('alpha',))
    >>> ctx = Context(iteration=1, alpha=0.5, threshold=None, episode=np.zeros(4, int))
    >>> sorted(rule.select(np.array([0.1, 0.9, 0.5, 0.2]), ctx, np.random.default_rng(0)).tolist())
    [1, 2]
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, cast, runtime_checkable

import numpy as np

from dadagger import selection
from dadagger.errors import UserError
from dadagger.plugins import import_attr

# Config keys that only a rule reads, with the value a rule that ignores them gets in a sweep
# (so configurations that differ only there collapse): alpha=1 is DAgger's "every state".
SELECTION_KEYS: dict[str, Any] = {"alpha": 1.0, "threshold": None}
# Keys that matter only when the rule scores disagreement (with dropout; an ensemble's size also
# shapes the policy, so it always matters).
SCORING_KEYS = ("members", "disagreement")


def _empty() -> np.ndarray:
    return np.zeros((0, 0))


@dataclass(frozen=True)
class Context:
    """What a rule may look at besides the scores, for the N states of one iteration's roll-outs.

    ``episode (N,)``: the roll-out episode of each state (states in time order within it).
    ``features()``: ``(N, F)`` the states in the learner's feature space (standardised
    observations for vectors, the CNN's embedding for images); ``labelled_features()``: the
    dataset's states in the same space; ``past_scores()``: the disagreement of every state
    visited in earlier iterations. The three are callables, computed only if a rule asks.
    """

    iteration: int
    alpha: float
    threshold: float | None
    episode: np.ndarray
    features: Callable[[], np.ndarray] = field(default=_empty)
    labelled_features: Callable[[], np.ndarray] = field(default=_empty)
    past_scores: Callable[[], np.ndarray] = field(default=lambda: np.zeros(0))


@runtime_checkable
class Rule(Protocol):
    # read-only, so that frozen dataclasses (the built-in rules) are rules
    @property
    def name(self) -> str: ...
    @property
    def description(self) -> str: ...
    @property
    def keys(self) -> tuple[str, ...]: ...
    @property
    def needs_scores(self) -> bool: ...

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        """Indices of the states to label, most wanted first (``scores`` is NaN if not needed)."""
        ...


@dataclass(frozen=True)
class Dagger:
    name: str = "dagger"
    description: str = "every visited state (DAgger; alpha=1)"
    keys: tuple[str, ...] = ()
    needs_scores: bool = False

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        return selection.select_all(len(scores))


@dataclass(frozen=True)
class RandomAlpha:
    name: str = "random"
    description: str = "an alpha fraction of the visited states, uniformly at random"
    keys: tuple[str, ...] = ("alpha",)
    needs_scores: bool = False

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        return selection.random_alpha(len(scores), context.alpha, rng)


@dataclass(frozen=True)
class TopAlpha:
    name: str = "dadagger"
    description: str = "the alpha fraction with the highest disagreement (the paper's rule)"
    keys: tuple[str, ...] = ("alpha",)
    needs_scores: bool = True

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        return selection.top_alpha(scores, context.alpha, rng)


@dataclass(frozen=True)
class Threshold:
    name: str = "threshold"
    description: str = "every state whose disagreement is >= threshold (an absolute cut)"
    keys: tuple[str, ...] = ("threshold",)
    needs_scores: bool = True

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        if context.threshold is None:  # the config refuses this; a library caller may not
            raise ValueError("the threshold rule needs a threshold")
        picked = selection.above_threshold(scores, context.threshold)
        return picked[np.argsort(-scores[picked], kind="stable")]


@dataclass(frozen=True)
class TimeSliced:
    name: str = "sliced"
    description: str = "the most uncertain state of each of ceil(alpha*N) equal time slices"
    keys: tuple[str, ...] = ("alpha",)
    needs_scores: bool = True

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        return selection.time_sliced_top(scores, context.alpha, rng)


@dataclass(frozen=True)
class KCenter:
    name: str = "kcenter"
    description: str = (
        "ceil(alpha*N) states by greedy k-center in feature space, distances "
        "weighted by disagreement (uncertain and spread out)"
    )
    keys: tuple[str, ...] = ("alpha",)
    needs_scores: bool = True

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        k = selection.n_selected(context.alpha, len(scores))
        return selection.weighted_k_center(context.features(), scores, k, rng)


@dataclass(frozen=True)
class Calibrated:
    name: str = "calibrated"
    description: str = (
        "disagreement above the (1 - alpha) quantile of all scores seen so far "
        "(ThriftyDAgger): labels fall as the learner grows confident"
    )
    keys: tuple[str, ...] = ("alpha",)
    needs_scores: bool = True

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        cut = selection.quantile_threshold(context.past_scores(), scores, context.alpha)
        above = selection.above_threshold(scores, cut)
        return above[np.lexsort((rng.permutation(len(above)), -scores[above]))]


@dataclass(frozen=True)
class Novelty:
    name: str = "novelty"
    description: str = "the alpha fraction farthest from every labelled state (feature space)"
    keys: tuple[str, ...] = ("alpha",)
    needs_scores: bool = False

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        distance = _novelty(context)
        return selection.top_alpha(distance, context.alpha, rng)


@dataclass(frozen=True)
class NovelDisagreement:
    name: str = "novel-disagreement"
    description: str = (
        "the alpha fraction ranked by disagreement times novelty (distance to "
        "the labelled set), each as a rank fraction"
    )
    keys: tuple[str, ...] = ("alpha",)
    needs_scores: bool = True

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        distance = _novelty(context)
        combined = selection.rank_fraction(scores) * selection.rank_fraction(distance)
        return selection.top_alpha(combined, context.alpha, rng)


def _novelty(context: Context) -> np.ndarray:
    """Each visited state's distance to its nearest labelled state, in feature space (0 for all
    when nothing is labelled yet, so no state is preferred)."""
    distance = selection.nearest_distance(context.features(), context.labelled_features())
    return np.where(np.isinf(distance), 0.0, distance)


RULES: dict[str, Rule] = {
    r.name: r
    for r in (
        TopAlpha(),
        RandomAlpha(),
        Dagger(),
        Threshold(),
        TimeSliced(),
        KCenter(),
        Calibrated(),
        Novelty(),
        NovelDisagreement(),
    )
}
# Marked from one environment of the label-efficiency benchmark (results/label-efficiency/
# README.md; 5 seeds, an unpaired test uncorrected for its many comparisons): its area under
# return against labels is above random querying's on HalfCheetah at every alpha, the only rule's
# area above random's anywhere there, and within the noise on Hopper and Car Racing. On final
# return other rules differ from random too (dadagger above on Hopper at alpha 0.05, below at
# 0.1). Building a Car Racing dataset from empty it is the worst rule
# (results/car-racing-empty-start/). Issue #21's benchmark v2 is to decide it with a corrected,
# paired test.
RECOMMENDED = "kcenter"


@functools.cache
def get(method: str) -> Rule:
    """A built-in rule by name, or a user's by ``package.module:attr`` / ``path/file.py:attr``."""
    if method in RULES:
        return RULES[method]
    if ":" not in method:
        raise UserError(
            f"--method {method!r}: not a built-in rule ({', '.join(RULES)}; see "
            "`dadagger methods`) and not of the form module:attr or file.py:attr"
        )
    obj = import_attr(method, "--method")
    if isinstance(obj, type):
        obj = obj()
    missing = [a for a in ("description", "keys", "needs_scores", "select") if not hasattr(obj, a)]
    if missing:
        raise UserError(
            f"--method {method!r}: not a rule (missing {', '.join(missing)}; "
            "see dadagger.rules.Rule)"
        )
    rule = cast(Rule, obj)  # its members were checked above
    unknown = sorted(set(rule.keys) - set(SELECTION_KEYS))
    if unknown:
        raise UserError(
            f"--method {method!r}: keys {unknown} are not selection keys "
            f"({', '.join(SELECTION_KEYS)})"
        )
    return rule


def uses(rule: Rule, key: str, uncertainty: str) -> bool:
    """Whether a run with this rule reads config ``key`` (for the selection and scoring keys;
    every other key always matters)."""
    if key in SELECTION_KEYS:
        return key in rule.keys
    if key in SCORING_KEYS:
        return rule.needs_scores or (key == "members" and uncertainty != "dropout")
    return True


def neutral(rule: Rule, uncertainty: str) -> dict[str, Any]:
    """The fixed values of the selection/scoring keys this rule ignores (members=1 for a rule
    that never scores dropout masks), so that configurations differing only there are one."""
    out = {k: v for k, v in SELECTION_KEYS.items() if not uses(rule, k, uncertainty)}
    if not uses(rule, "members", uncertainty):
        out["members"] = 1
    return out


def problems(rule: Rule, cfg: Any) -> list[str]:
    """What a config lacks for this rule (config validation asks here, never by name)."""
    out = [f"method={cfg.method} needs --{k}" for k in rule.keys if getattr(cfg, k) is None]
    if rule.needs_scores and cfg.members < 2:
        out.append(
            f"members (M) must be >= 2 to measure disagreement with {cfg.uncertainty}, "
            f"got {cfg.members}"
        )
    if rule.needs_scores and cfg.uncertainty == "dropout" and cfg.dropout <= 0:
        out.append("dropout scoring needs dropout > 0 (or use uncertainty=ensemble)")
    return out


def describe(method: str) -> dict[str, Any]:
    """One rule as `dadagger methods --json` lists it."""
    rule = get(method)
    keys = [*rule.keys, *(SCORING_KEYS if rule.needs_scores else ())]
    return {
        "name": method,
        "description": rule.description,
        "keys": keys,
        "needs_scores": rule.needs_scores,
        "recommended": method == RECOMMENDED,
    }


def label(config: dict[str, Any]) -> str:
    """A short human name of a configuration's rule, e.g. ``dadagger M=10 α=0.1``."""
    rule = get(config["method"])
    parts = [config["method"]]
    if uses(rule, "members", config.get("uncertainty", "dropout")) and rule.needs_scores:
        parts.append(f"M={config['members']}")
    parts += [
        f"{'α' if k == 'alpha' else k}={config[k]:g}"
        for k in rule.keys
        if config.get(k) is not None
    ]
    return " ".join(parts)
