"""Query rules: which of one iteration's visited states go to the expert.

A rule is a :class:`Rule` built with its hyperparameters, as a scikit-learn estimator is
(``KCenter(alpha=0.1)``): they are its constructor's arguments, read back by name
(``Rule.parameters``) for config checks, sweeps and reports, and :func:`from_config` builds the
run's rule from its config: a parameter named ``alpha`` or ``threshold`` from that config key,
every other from ``rule_kwargs``. ``Rule.select`` checks what the rule's ``_select`` returns.
Built-ins are in :data:`RULES`; ``--method package.module:attr`` or ``--method
path/to/file.py:attr`` names a user's rule class.

A rule with a hyperparameter of its own, ``window`` (``--rule-kwargs window=3``, or
``rule_kwargs: {window: 3}`` in a config file; a sweep block varies it with
``rule_kwargs: [{window: 1}, {window: 3}]``):

    >>> @dataclass(frozen=True, kw_only=True)
    ... class LastStates(AlphaRule):
    ...     '''the last ``window`` states of each stretch of 1/alpha states'''
    ...     name = "last-states"
    ...     needs_scores = False
    ...     window: int = 1
    ...
    ...     def _select(self, scores, context, rng):
    ...         stretch = max(1, round(1 / self.alpha))
    ...         return np.flatnonzero(np.arange(len(scores)) % stretch >= stretch - self.window)
    >>> rule = LastStates(alpha=0.5, window=1)
    >>> rule.select(np.zeros(6), Context(iteration=1, episode=np.zeros(6, int)), None).tolist()
    [1, 3, 5]
    >>> rule.get_params(), rule.description
    ({'alpha': 0.5, 'window': 1}, 'the last ``window`` states of each stretch of 1/alpha states')
    >>> sorted(TopAlpha(alpha=0.5).select(np.array([0.1, 0.9, 0.5, 0.2]),
    ...     Context(iteration=1, episode=np.zeros(4, int)), np.random.default_rng(0)).tolist())
    [1, 2]
"""

from __future__ import annotations

import abc
import functools
import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from dadagger.algorithm import selection
from dadagger.errors import UserError
from dadagger.plugins import import_attr

if TYPE_CHECKING:
    from dadagger.config import RuleConfig

# Config keys of their own that a rule's parameter of the same name takes its value from, with
# the value a rule without that parameter gets in a sweep (so configurations that differ only
# there collapse): alpha=1 is DAgger's "every state".
SELECTION_KEYS: dict[str, Any] = {"alpha": 1.0, "threshold": None}
# Keys that matter only when the rule scores disagreement (with dropout; an ensemble's size also
# shapes the policy, so it always matters).
SCORING_KEYS = ("members", "disagreement")


def _empty() -> np.ndarray:
    return np.zeros((0, 0))


@dataclass(frozen=True)
class PastErrors:
    """The states queried in earlier iterations (not the start set's), each with the action
    error that the learner of its time (the one that drove that roll-out, before it learnt the
    label) made there against the expert's label: ``features (P, F)`` in the current learner's
    feature space, ``errors (P,)`` (``ActionCoding.error`` of its action, dropout off, members
    averaged), ``iteration (P,)`` the iteration each was queried in."""

    features: np.ndarray
    errors: np.ndarray
    iteration: np.ndarray


def _no_errors() -> PastErrors:
    return PastErrors(np.zeros((0, 0)), np.zeros(0), np.zeros(0, int))


@dataclass(frozen=True)
class EpisodeEnds:
    """How each of the E roll-out episodes ended: ``terminated (E,)`` and ``truncated (E,)``
    (Gymnasium's flags on its last step; both False for an episode cut short by the runner),
    ``success (E,)`` 1.0, 0.0 or NaN where the env reports none (or a recording predates it).
    ``failed``: terminated without success (truncated alone, by a time limit, is no failure).

    >>> ends = EpisodeEnds(np.array([True, True, False]), np.array([False, False, True]),
    ...                    np.array([np.nan, 1.0, np.nan]))
    >>> ends.failed.tolist()
    [True, False, False]
    """

    terminated: np.ndarray
    truncated: np.ndarray
    success: np.ndarray

    @property
    def failed(self) -> np.ndarray:
        return np.asarray(self.terminated, bool) & ~(np.asarray(self.success) == 1.0)


def _no_ends() -> EpisodeEnds:
    raise UserError(
        "this rule reads how the roll-out episodes ended (Context.episode_ends), which this "
        "Context was not given (the loop and the replay screen give it)"
    )


@dataclass(frozen=True)
class Context:
    """What a rule may look at besides the scores, for the N states of one iteration's roll-outs.

    ``episode (N,)``: the roll-out episode of each state (states in time order within it).
    ``features()``: ``(N, F)`` the states in the learner's feature space (standardised
    observations for vectors, the CNN's embedding for images); ``labelled_features()``: the
    dataset's states in the same space; ``past_scores()``: the disagreement of every state
    visited in earlier iterations; ``past_errors()``: the earlier queried states with the error
    the learner of their time made there (``PastErrors``); ``action_change()``: ``(N,)`` how far
    the learner's last fit moved its action on each state (the distance, in units of the action
    range, between the actions of the learner that drove and of the one before it, dropout off;
    empty at iteration 1); ``episode_ends()``: how each episode ended (``EpisodeEnds``). The six
    are callables, computed only if a rule asks.
    """

    iteration: int
    episode: np.ndarray
    features: Callable[[], np.ndarray] = field(default=_empty)
    labelled_features: Callable[[], np.ndarray] = field(default=_empty)
    past_scores: Callable[[], np.ndarray] = field(default=lambda: np.zeros(0))
    past_errors: Callable[[], PastErrors] = field(default=_no_errors)
    action_change: Callable[[], np.ndarray] = field(default=lambda: np.zeros(0))
    episode_ends: Callable[[], EpisodeEnds] = field(default=_no_ends)


class Rule(abc.ABC):
    """A query rule: ``select(scores, context, rng)`` returns the indices of the states to label,
    most wanted first (the order a label budget truncates in; ``scores`` is NaN if the rule does
    not need them). Subclasses implement ``_select``; ``select`` checks its answer (a 1-D array
    of unique integer indices in ``0..N-1``) as SB3's ``predict`` does around ``_predict``.

    Class attributes: ``name`` (required: what configs, reports and ``dadagger methods`` call the
    rule), ``needs_scores`` (default True: then ``members`` must be at least 2; False: ``scores``
    is NaN and no masks are drawn) and ``description`` (default: the first paragraph of the
    class docstring). The constructor's named arguments are the hyperparameters.
    """

    name: ClassVar[str]
    description: ClassVar[str] = ""
    needs_scores: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "select" in vars(cls):
            raise TypeError(f"{cls.__qualname__}: implement _select; Rule.select checks it")
        if "_select" in vars(cls) and not (
            isinstance(getattr(cls, "name", None), str) and cls.name
        ):
            raise TypeError(
                f"{cls.__qualname__}: a rule needs a name, a class attribute (name = "
                '"my-rule"): configs, reports and `dadagger methods` call it by that'
            )
        doc = vars(cls).get("__doc__") or ""
        if "description" not in vars(cls):  # not the docstring of a class above it
            cls.description = " ".join(inspect.cleandoc(doc).split("\n\n")[0].split())

    @classmethod
    def parameters(cls) -> dict[str, inspect.Parameter]:
        """The hyperparameters: the constructor's named arguments, in order (annotations
        evaluated where they can be)."""
        try:
            signature = inspect.signature(cls, eval_str=True)
        except Exception:  # an annotation that does not evaluate here: keep it unchecked
            signature = inspect.signature(cls)
        variadic = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
        return {n: p for n, p in signature.parameters.items() if p.kind not in variadic}

    def get_params(self) -> dict[str, Any]:
        """The hyperparameters' values, by name (scikit-learn's ``get_params``)."""
        return {name: getattr(self, name) for name in self.parameters()}

    def select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> np.ndarray:
        """Indices of the states to label, most wanted first: ``_select``'s answer, checked."""
        return _checked(self._select(scores, context, rng), len(scores), self.name)

    @abc.abstractmethod
    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        """Indices of the states to label, most wanted first (an array or a list of ints)."""


def _checked(picked: object, n: int, name: str) -> np.ndarray:
    """A rule's answer as unique in-range indices, or a clear error naming the rule."""
    out = np.asarray(picked)
    if out.size == 0:
        return np.zeros(0, dtype=int)
    if out.ndim != 1 or not np.issubdtype(out.dtype, np.integer):
        raise UserError(
            f"rule {name}: select() must return a 1-D array of indices, got "
            f"{out.dtype} of shape {out.shape}"
        )
    if out.min() < 0 or out.max() >= n or len(np.unique(out)) != len(out):
        raise UserError(
            f"rule {name}: select() returned indices outside 0..{n - 1} or repeated ones"
        )
    return out.astype(int)


@dataclass(frozen=True, kw_only=True)
class AlphaRule(Rule):
    """A rule that spends about an ``alpha`` fraction of the visited states (in (0, 1])."""

    alpha: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {self.alpha}")


@dataclass(frozen=True)
class Dagger(Rule):
    """every visited state (DAgger; alpha=1)"""

    name = "dagger"
    needs_scores = False

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        return selection.select_all(len(scores))


@dataclass(frozen=True, kw_only=True)
class RandomAlpha(AlphaRule):
    """an alpha fraction of the visited states, uniformly at random"""

    name = "random"
    needs_scores = False
    # another, independent draw of the same rule (0: the run's own): random against random with
    # stream 1 is the benchmark's A/A comparison, whose verdicts are all false positives
    stream: int = 0

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        if self.stream:
            rng = np.random.default_rng([int(rng.integers(2**63)), self.stream])
        return selection.random_alpha(len(scores), self.alpha, rng)


@dataclass(frozen=True, kw_only=True)
class TopAlpha(AlphaRule):
    """the alpha fraction with the highest disagreement (the paper's rule)"""

    name = "dadagger"

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        return selection.top_alpha(scores, self.alpha, rng)


@dataclass(frozen=True, kw_only=True)
class Threshold(Rule):
    """every state whose disagreement is >= threshold (an absolute cut)"""

    name = "threshold"
    threshold: float

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        picked = selection.above_threshold(scores, self.threshold)
        return picked[np.argsort(-scores[picked], kind="stable")]


@dataclass(frozen=True, kw_only=True)
class TimeSliced(AlphaRule):
    """the most uncertain state of each of ceil(alpha*N) equal time slices"""

    name = "sliced"

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        return selection.time_sliced_top(scores, self.alpha, rng)


@dataclass(frozen=True, kw_only=True)
class KCenter(AlphaRule):
    """ceil(alpha*N) states by greedy k-center in feature space, distances weighted by
    disagreement (uncertain and spread out)"""

    name = "kcenter"

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        k = selection.n_selected(self.alpha, len(scores))
        return selection.weighted_k_center(context.features(), scores, k, rng)


@dataclass(frozen=True, kw_only=True)
class Calibrated(AlphaRule):
    """disagreement above the (1 - alpha) quantile of all scores seen so far (ThriftyDAgger):
    labels fall as the learner grows confident"""

    name = "calibrated"

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        cut = selection.quantile_threshold(context.past_scores(), scores, self.alpha)
        above = selection.above_threshold(scores, cut)
        return above[np.lexsort((rng.permutation(len(above)), -scores[above]))]


@dataclass(frozen=True, kw_only=True)
class Novelty(AlphaRule):
    """the alpha fraction farthest from every labelled state (feature space)"""

    name = "novelty"
    needs_scores = False

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        return selection.top_alpha(_novelty(context), self.alpha, rng)


@dataclass(frozen=True, kw_only=True)
class NovelDisagreement(AlphaRule):
    """the alpha fraction ranked by disagreement times novelty (distance to the labelled set),
    each as a rank fraction"""

    name = "novel-disagreement"

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        combined = selection.rank_fraction(scores) * selection.rank_fraction(_novelty(context))
        return selection.top_alpha(combined, self.alpha, rng)


@dataclass(frozen=True, kw_only=True)
class PredictedError(AlphaRule):
    """the alpha fraction with the largest predicted action error: the mean error of the
    `neighbours` nearest earlier queried states (feature space), each the error the learner of
    its time made there (SafeDAgger's learned deviation); by disagreement until there are past
    errors"""

    name = "predicted-error"
    neighbours: int = 10

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.neighbours < 1:
            raise ValueError(f"neighbours must be >= 1, got {self.neighbours}")

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        past = context.past_errors()
        if not len(past.errors):
            return selection.top_alpha(scores, self.alpha, rng)
        predicted = selection.nearest_mean(
            context.features(), past.features, past.errors, self.neighbours
        )
        return selection.top_alpha(predicted, self.alpha, rng)


@dataclass(frozen=True, kw_only=True)
class NovelError(PredictedError):
    """the alpha fraction ranked by predicted error (predicted-error's) times novelty (distance
    to the labelled set), each as a rank fraction; by novelty until there are past errors"""

    name = "novel-error"
    needs_scores = False

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        past, novelty = context.past_errors(), _novelty(context)
        if not len(past.errors):
            return selection.top_alpha(novelty, self.alpha, rng)
        predicted = selection.nearest_mean(
            context.features(), past.features, past.errors, self.neighbours
        )
        combined = selection.rank_fraction(predicted) * selection.rank_fraction(novelty)
        return selection.top_alpha(combined, self.alpha, rng)


@dataclass(frozen=True, kw_only=True)
class ActionChange(AlphaRule):
    """the alpha fraction whose action the learner's last fit moved most (its action against
    the previous iteration's learner's, dropout off: two iterates as an ensemble); by
    disagreement at the first iteration"""

    name = "action-change"

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        change = context.action_change()
        return selection.top_alpha(change if len(change) else scores, self.alpha, rng)


@dataclass(frozen=True, kw_only=True)
class FailureAware(AlphaRule):
    """the last `window` states before each failed end (terminated without success; a time
    limit is no failure), nearest the end first, then the rest by disagreement"""

    name = "failure-aware"
    window: int = 20

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window}")

    def _select(self, scores: np.ndarray, context: Context, rng: np.random.Generator) -> Any:
        k = selection.n_selected(self.alpha, len(scores))
        to_end = selection.steps_to_end(context.episode)
        before_failure = context.episode_ends().failed[context.episode] & (to_end < self.window)
        # first key: before a failure; then nearer its end; then disagreement; then at random
        near = np.where(before_failure, to_end, self.window)
        order = np.lexsort((rng.permutation(len(scores)), -scores, near, ~before_failure))
        return order[:k]


def _novelty(context: Context) -> np.ndarray:
    """Each visited state's distance to its nearest labelled state, in feature space (0 for all
    when nothing is labelled yet, so no state is preferred)."""
    distance = selection.nearest_distance(context.features(), context.labelled_features())
    return np.where(np.isinf(distance), 0.0, distance)


RULES: dict[str, type[Rule]] = {
    r.name: r
    for r in (
        TopAlpha,
        RandomAlpha,
        Dagger,
        Threshold,
        TimeSliced,
        KCenter,
        Calibrated,
        Novelty,
        NovelDisagreement,
        PredictedError,
        NovelError,
        ActionChange,
        FailureAware,
    )
}


@functools.cache
def rule_class(method: str) -> type[Rule]:
    """A built-in rule by name, or a user's rule class by ``package.module:attr`` /
    ``path/file.py:attr``."""
    if method in RULES:
        return RULES[method]
    if ":" not in method:
        raise UserError(
            f"--method {method!r}: not a built-in rule ({', '.join(RULES)}; see "
            "`dadagger methods`) and not of the form module:attr or file.py:attr"
        )
    obj = import_attr(method, "--method")
    if isinstance(obj, Rule):
        raise UserError(
            f"--method {method!r}: an instance; name its class, which the run builds with its "
            "parameters from the config (alpha, threshold, rule_kwargs)"
        )
    if not (isinstance(obj, type) and issubclass(obj, Rule)):
        raise UserError(
            f"--method {method!r}: not a rule (a subclass of dadagger.algorithm.rules.Rule; see "
            "docs/writing-a-rule.md)"
        )
    if inspect.isabstract(obj):
        raise UserError(f"--method {method!r}: {obj.__name__} does not implement _select")
    return obj


def from_config(cfg: RuleConfig) -> Rule:
    """The run's rule (``cfg.method``) built with its parameters: ``alpha`` and ``threshold``
    from the config keys of that name, every other from ``cfg.rule_kwargs``."""
    cls = rule_class(cfg.method)
    return cls(**_arguments(cls, cfg))


def _arguments(cls: type[Rule], cfg: RuleConfig) -> dict[str, Any]:
    params = cls.parameters()
    flat = {k: getattr(cfg, k) for k in SELECTION_KEYS if k in params}
    return {**{k: v for k, v in flat.items() if v is not None}, **cfg.rule_kwargs}


def problems(cfg: RuleConfig) -> list[str]:
    """What a config lacks for its rule, or gives it wrongly (config validation asks here, never
    by name); last, the rule's own checks (a ValueError of its constructor). (What scoring a
    rule ``needs_scores`` takes, the config checks with the scoring keys.)"""
    from dadagger.config import type_problem  # config imports this module to check a config

    cls, method = rule_class(cfg.method), cfg.method
    params, given = cls.parameters(), cfg.rule_kwargs
    out = [
        f"rule_kwargs {k}: {k} is a config key of its own (--{k})"
        for k in given
        if k in SELECTION_KEYS
    ]
    unknown = sorted(set(given) - set(params) - set(SELECTION_KEYS))
    if unknown:
        out.append(
            f"rule_kwargs: method={method} takes no {', '.join(unknown)} "
            f"(its parameters: {', '.join(params) or 'none'})"
        )
    arguments = _arguments(cls, cfg)
    for k, p in params.items():
        if p.default is p.empty and k not in arguments:
            out.append(
                f"method={method} needs --{k}"
                if k in SELECTION_KEYS
                else f"method={method} needs rule_kwargs {k} (--rule-kwargs {k}=VALUE)"
            )
        elif k in given and k not in SELECTION_KEYS and p.annotation is not p.empty:
            wanted = type_problem(given[k], p.annotation)
            if wanted:
                out.append(f"rule_kwargs {k} must be {wanted}, got {given[k]!r}")
    if not out:
        try:
            cls(**arguments)
        except ValueError as exc:  # the rule's own check of a parameter, which names it
            out.append(str(exc))
        except TypeError as exc:
            out.append(f"method={method}: {exc}")
    return out


def uses(rule: type[Rule] | Rule, key: str, uncertainty: str) -> bool:
    """Whether a run with this rule reads config ``key`` (for the selection and scoring keys;
    every other key always matters)."""
    if key in SELECTION_KEYS:
        return key in rule.parameters()
    if key in SCORING_KEYS:
        return rule.needs_scores or (key == "members" and uncertainty != "dropout")
    return True


def neutral(rule: type[Rule] | Rule, uncertainty: str) -> dict[str, Any]:
    """The fixed values of the selection/scoring keys this rule ignores (members=1 for a rule
    that never scores dropout masks; ``rule_kwargs`` for one with no parameters of its own), so
    that configurations differing only there are one."""
    out = {k: v for k, v in SELECTION_KEYS.items() if not uses(rule, k, uncertainty)}
    if not uses(rule, "members", uncertainty):
        out["members"] = 1
    if set(rule.parameters()) <= set(SELECTION_KEYS):
        out["rule_kwargs"] = {}
    return out
