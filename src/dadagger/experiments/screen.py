"""The replay screen: every query rule's error capture on the same recorded states, offline.

A run made with ``record_rollouts`` keeps each iteration's roll-out. For each iteration i >= 1
the screen asks the run's expert about every recorded state (diagnostic answers, never learnt
from), rebuilds what a rule saw there (the learner of iteration i-1, which drove the roll-out:
its disagreement scores, its features, the states labelled before i, the earlier scores) and
measures each rule's *capture*: the share of the learner's total action error that its selection
holds, over the share of the states it selects. Random querying's capture is 1 in expectation; a
rule that finds the learner's mistakes is above 1. Every rule sees the same states, errors and
rng (the one the run's own rule got: seed, iteration), so rules are compared paired by state,
and a few runs tell which rules are worth the full benchmark.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dadagger.algorithm import rules
from dadagger.config import (
    EXTENDABLE_KEYS,
    NetConfig,
    RuleConfig,
    RunConfig,
    ScoringConfig,
)
from dadagger.errors import UserError
from dadagger.storage.runstate import FileEntry, IterationFile, RunState

LABELLED_LIMIT = 20_000  # the loop's: novelty measures against at most this many labelled states
# A re-asked label further than this (in units of the action range) from the one the run
# recorded is another answer: the expert is not deterministic, and its diagnostic answers
# would not be the run's.
LABEL_TOLERANCE = 1e-4
SCORE_RTOL = 1e-5  # recomputed scores this close to the recorded ones reproduce them
EXPECTED = "random (expectation)"


@dataclass(frozen=True)
class Candidate:
    """A rule as the screen runs it: ``label`` names its rows; ``draw`` numbers random's draws
    (0 is the run's own draw: random with ``stream`` 0)."""

    label: str
    rule: rules.Rule
    draw: int | None = None


@dataclass(frozen=True)
class Replayed:
    """One iteration of one run as every rule sees it: ``errors (N,)`` the learner's action error
    on each state (``ActionCoding.error`` against the expert's answer), ``scores (N,)`` the
    disagreement of the learner that drove (NaN where no rule scores), ``context`` the rest of
    what a rule may look at, ``queried (N,)`` the run's own selection and ``online`` its own
    ``error_capture`` where it measured one (``diagnose_missed``), else None."""

    run: str
    seed: int
    iteration: int
    errors: np.ndarray
    scores: np.ndarray
    context: rules.Context
    queried: np.ndarray
    online: float | None
    scores_source: str
    successes_recorded: bool = True


@dataclass(frozen=True)
class Screen:
    """A screen's result: ``rows`` (one per run, iteration and rule), ``notes`` (what was left
    out), the runs' shared ``config``, their names, the ``expert`` asked and ``label_gap`` (the
    largest gap between its answers and the run's labels on the queried states, in units of the
    action range); ``screen_report.summarise(rows)`` gives one row per rule."""

    rows: list[dict[str, Any]]
    notes: list[str]
    config: RunConfig
    runs: list[str]
    expert: str
    label_gap: float


def capture(errors: np.ndarray, picked: np.ndarray) -> dict[str, float]:
    """What a selection ``picked`` holds of the errors ``(N,)``: ``selected_share`` (k / N),
    ``error_share`` (the selected errors' sum over the total), ``capture`` (their ratio: 1 for
    random querying in expectation), ``random_sd``, the exact standard deviation of random
    querying's capture at the same k on these errors (k drawn without replacement), and
    ``ceiling``, the capture of the k states of largest error (the most any k states hold); NaN
    where undefined (no error at all, or nothing selected).

    Examples:
        >>> errors = np.array([0.0, 0.0, 1.0, 3.0])
        >>> {k: round(v, 3) for k, v in capture(errors, np.array([2])).items()}
        {'selected_share': 0.25, 'error_share': 0.25, 'capture': 1.0, 'random_sd': 1.225, \
'ceiling': 3.0}
    """
    n, k, total = len(errors), len(picked), float(np.sum(errors))
    share = k / n if n else math.nan
    if total <= 0 or k == 0:
        return {
            "selected_share": share,
            "error_share": math.nan if total <= 0 else 0.0,
            "capture": math.nan,
            "random_sd": math.nan,
            "ceiling": math.nan,
        }
    error_share = float(np.sum(errors[picked])) / total
    largest = float(np.sum(np.sort(errors)[::-1][:k])) / total
    return {
        "selected_share": share,
        "error_share": error_share,
        "capture": error_share / share,
        "random_sd": random_sd(errors, k),
        "ceiling": largest / share,
    }


def random_sd(errors: np.ndarray, k: int) -> float:
    """The standard deviation of random querying's capture when it draws ``k`` of the ``N``
    states without replacement: (sigma / mean) * sqrt((N - k) / (k (N - 1))), sigma the errors'
    population standard deviation."""
    n, mean = len(errors), float(np.mean(errors))
    if k == 0 or mean <= 0:
        return math.nan
    if n == 1:
        return 0.0
    return float(np.std(errors)) / mean * math.sqrt((n - k) / (k * (n - 1)))


def find_runs(paths: Sequence[Path]) -> list[Path]:
    """The run directories of ``paths``: each a run directory, or a sweep directory whose
    ``runs/*`` are."""
    found: list[Path] = []
    for path in paths:
        if (path / "state.json").is_file():
            found.append(path)
            continue
        inner = sorted(p.parent for p in path.glob("runs/*/state.json"))
        if not inner:
            raise UserError(
                f"{path}: not a run directory (no state.json) nor a sweep directory (no "
                "runs/*/state.json)"
            )
        found += inner
    return found


def read_config(path: Path) -> RunConfig:
    try:
        data = json.loads((path / "config.json").read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: no readable config.json ({exc})") from None
    return RunConfig.from_dict(data, str(path / "config.json"))


def one_configuration(configs: dict[Path, RunConfig]) -> RunConfig:
    """The configuration the runs share (they may differ in seed and the keys a resume may
    change); a clear error naming what differs otherwise."""
    ignored = {"seed", *EXTENDABLE_KEYS}
    (first, base), *rest = configs.items()
    for path, cfg in rest:
        a, b = base.to_dict(), cfg.to_dict()
        differ = sorted(k for k in a if k not in ignored and a[k] != b[k])
        if differ:
            raise UserError(
                f"{path}: differs from {first} in {', '.join(differ)}; screen the runs of one "
                "configuration (its seeds) at a time"
            )
    for path, cfg in configs.items():
        if not cfg.record_rollouts:
            raise UserError(
                f"{path}: its roll-outs were not recorded (record_rollouts is false); the screen "
                "replays them: run with --record-rollouts"
            )
    return base


def candidates(
    cfg: RunConfig,
    methods: Sequence[str] | None,
    *,
    overrides: dict[str, Any],
    draws: int,
) -> tuple[list[Candidate], list[str]]:
    """The rules to screen, built as a run of ``cfg`` with each would build its own: alpha,
    threshold and members from ``overrides`` where given, else the run's; ``rule_kwargs`` from
    ``overrides`` to each rule whose parameters name them (and the run's own to its own rule).
    ``methods`` None: every built-in rule and the run's own (threshold only with a threshold).
    Random is ``draws`` draws (streams 0..draws-1). Returns them and notes of what was left
    out."""
    given_kwargs = overrides.get("rule_kwargs", {})
    chosen = list(methods) if methods else list(dict.fromkeys([*rules.RULES, cfg.method]))
    notes, out, taken = [], [], set()
    for method in chosen:
        cls = rules.rule_class(method)
        params = cls.parameters()
        taken |= set(params) & set(given_kwargs)
        threshold = overrides.get("threshold", cfg.threshold)
        if not methods and "threshold" in params and threshold is None:
            notes.append(f"{method}: not screened (it needs --threshold, an absolute cut)")
            continue
        kwargs = {
            **(cfg.rule_kwargs if method == cfg.method else {}),
            **{k: v for k, v in given_kwargs.items() if k in params},
        }
        streams = range(draws) if cls is rules.RandomAlpha else [None]
        for draw in streams:
            extra = {} if draw is None else {"stream": draw}
            out.append(Candidate(method, _build(cfg, method, overrides, {**kwargs, **extra}), draw))
    unknown = sorted(set(given_kwargs) - taken)
    if unknown:
        raise UserError(
            f"--rule-kwargs: no screened rule takes {', '.join(unknown)} (see `dadagger methods`)"
        )
    return out, notes


def _build(cfg: RunConfig, method: str, overrides: dict[str, Any], kwargs: dict) -> rules.Rule:
    """The rule ``method`` as a run of ``cfg`` with these keys would build it (its checks)."""
    keys = {k: v for k, v in overrides.items() if k in ("alpha", "threshold", "members")}
    try:
        built = cfg.replace(method=method, rule_kwargs=kwargs, **keys)  # the run's checks
        return rules.from_config(built.part(RuleConfig))
    except UserError as exc:
        raise UserError(
            f"--methods {method}: {str(exc).removeprefix('invalid config: ')}"
        ) from None


def replay(
    path: Path, cfg: RunConfig, expert: Any, *, members: int, needs_scores: bool
) -> Iterator[tuple[Replayed, float]]:
    """Each recorded iteration i >= 1 of the run in ``path`` as the rules see it, with the
    largest gap between the expert's answers now and the labels the run recorded (in units of
    the action range; 0 where nothing was queried). ``members``: the dropout masks (or members)
    of the scores; ``needs_scores``: whether any rule reads them (else they are NaN)."""
    import torch

    from dadagger.envs import make_env
    from dadagger.learner.model import Learner, PastLearners
    from dadagger.storage.data import DatasetStore
    from dadagger.storage.rundir import RunDir

    torch.set_num_threads(cfg.threads)  # the run's: its scores then come back bitwise
    env = make_env(cfg.env, **cfg.env_kwargs)
    spaces = env.observation_space, env.action_space
    env.close()
    scored = cfg.replace(device="cpu", members=members)
    learner = Learner(scored.part(NetConfig), scored.part(ScoringConfig), *spaces)
    run_dir = RunDir(path)  # its lock: a run is not screened while it writes
    try:
        state = run_dir.read_state() or RunState()
        past_learners = PastLearners(  # as the loop has them
            lambda: Learner(scored.part(NetConfig), scored.part(ScoringConfig), *spaces),
            lambda j: run_dir.load_checkpoint(_checkpoint(state, j, path)),
        )
        entries = sorted(
            (e for e in state.rollouts if 1 <= e["iteration"] <= state.completed),
            key=lambda e: e["iteration"],
        )
        if not entries:
            raise UserError(f"{path}: no recorded roll-out of an iteration >= 1 yet")
        store = DatasetStore(run_dir.dataset_path)
        labelled = np.asarray(store["iteration"][: state.dataset_rows])
        online = {r["iteration"]: r.get("error_capture") for r in state.metrics}
        metrics = {r["iteration"]: r for r in state.metrics}
        past: list[np.ndarray] = []
        for entry in entries:
            i = entry["iteration"]
            rec = _load_rollout(run_dir, entry)
            learner.net.load_state_dict(run_dir.load_checkpoint(_checkpoint(state, i - 1, path)))
            errors, gap = _errors(learner.coding, expert, rec)
            recorded_ok = members == cfg.members
            scores, source = _scores(learner, rec, cfg.seed, i, needs_scores, recorded_ok)
            context = _context(learner, rec, store, int(np.sum(labelled < i)), past, i)
            context = dataclasses.replace(
                context,
                past_errors=functools.cache(
                    lambda i=i: past_learners.errors_before(i, store, learner.features)
                ),
                action_change=functools.cache(
                    lambda i=i, obs=rec["obs"]: past_learners.change(i, obs, learner)
                ),
                episode_ends=functools.partial(_episode_ends, rec),
            )
            row = metrics[i]
            share = row["queries"] / row["visited_states"] if row["visited_states"] else math.nan
            yield (
                Replayed(
                    run=path.name,
                    seed=cfg.seed,
                    iteration=i,
                    errors=errors,
                    scores=scores,
                    context=context,
                    queried=rec["queried"],
                    online=None if (found := online.get(i)) is None else found / share,
                    scores_source=source,
                    successes_recorded="successes" in rec,
                ),
                gap,
            )
            if len(scores) and np.isfinite(scores).all():
                past.append(scores)
    finally:
        run_dir.close()


def _checkpoint(state: RunState, iteration: int, path: Path) -> FileEntry:
    found = state.checkpoint_of(iteration)
    if found is None:
        raise UserError(
            f"{path}: no checkpoint iter_{iteration:04d}.pt in state.json (the learner of "
            f"iteration {iteration + 1}'s roll-out)"
        )
    return found


def _episode_ends(rec: dict[str, np.ndarray]) -> rules.EpisodeEnds:
    """How each recorded episode ended, as the loop's rule saw it: its last step's flags, and
    its success where the recording has one (recordings of older versions have none: NaN)."""
    last = np.cumsum(rec["lengths"]) - 1
    success = rec["successes"] if "successes" in rec else np.full(len(last), np.nan)
    return rules.EpisodeEnds(
        terminated=np.asarray(rec["terminated"][last], bool),
        truncated=np.asarray(rec["truncated"][last], bool),
        success=np.asarray(success, np.float64),
    )


def _load_rollout(run_dir: Any, entry: IterationFile) -> dict[str, np.ndarray]:
    from dadagger.storage.rundir import sha256_file

    path = run_dir.path / entry["file"]
    if not path.exists() or sha256_file(path) != entry["sha256"]:
        raise UserError(f"{path}: missing, or does not match its checksum in state.json")
    with np.load(path, allow_pickle=False) as f:
        return dict(f)


def _errors(coding: Any, expert: Any, rec: dict[str, np.ndarray]) -> tuple[np.ndarray, float]:
    """The learner's action error on every recorded state (the expert asked about them all at
    once, as ``diagnose_missed`` asks), and the largest gap between its answers and the labels
    the run recorded on the queried states."""
    if expert.uses_privileged and "expert_input" not in rec:
        raise UserError("a privileged expert needs roll-outs recorded with expert_input")
    answers = expert(rec["expert_input"] if expert.uses_privileged else rec["obs"])
    queried = rec["queried"]
    gap = (
        float(np.max(coding.error(answers[queried], rec["expert_action"][queried])))
        if queried.any()
        else 0.0
    )
    return coding.error(rec["actions"], answers), gap


def _scores(
    learner: Any, rec: dict, seed: int, i: int, needs: bool, recorded_ok: bool
) -> tuple[np.ndarray, str]:
    """The disagreement each rule sees: the run's recorded scores where it scored (checked
    against a recomputation), else recomputed with the learner of iteration i-1, dropout on,
    torch seeded as the loop seeds its score phase (so the masks are the run's own)."""
    import torch

    from dadagger.algorithm.seeding import PHASES

    recorded = np.asarray(rec["scores"], np.float64)
    have = recorded_ok and len(recorded) > 0 and bool(np.isfinite(recorded).all())
    if not needs:
        return np.full(len(rec["obs"]), np.nan), "none"
    torch.manual_seed(int(np.random.default_rng([seed, i, PHASES["score"]]).integers(2**63 - 1)))
    fresh = learner.scores(rec["obs"])
    if not have:
        return fresh, "recomputed"
    if np.allclose(fresh, recorded, rtol=SCORE_RTOL, atol=1e-12):
        return recorded, "recorded (recomputed the same)"
    gap = float(np.max(np.abs(fresh - recorded) / np.maximum(np.abs(recorded), 1e-12)))
    return recorded, f"recorded (a recomputation differs, by up to {gap:.2g} relative)"


def _context(
    learner: Any, rec: dict, store: Any, n_labelled: int, past: list[np.ndarray], i: int
) -> rules.Context:
    """What the loop's rule saw at iteration i: episodes, features of the learner of i-1, the
    states labelled before i (the store's first ``n_labelled`` rows, spread as the loop spreads
    them), the earlier iterations' scores. Each computed once, when a rule first asks."""
    obs = rec["obs"]
    rows = (
        np.arange(n_labelled)
        if n_labelled <= LABELLED_LIMIT
        else np.linspace(0, n_labelled - 1, LABELLED_LIMIT).astype(int)
    )
    history = np.concatenate(past) if past else np.zeros(0)
    return rules.Context(
        iteration=i,
        episode=np.repeat(np.arange(len(rec["lengths"])), rec["lengths"]),
        features=functools.cache(lambda: learner.features(obs)),
        labelled_features=functools.cache(
            lambda: learner.features(store.columns["obs"].take(rows))
        ),
        past_scores=lambda: history,
    )


def measure(
    it: Replayed, cand: Candidate, own: tuple[str, dict[str, Any]] | None
) -> dict[str, Any]:
    """One rule on one replayed iteration: its selection, with the rng the run's own rule got
    there, and what it holds (``capture``). ``own``: the run's own rule (method, parameters):
    its rows say whether the screen reproduced the run's selection."""
    from dadagger.algorithm.seeding import PHASES

    rule = cand.rule
    scores = it.scores if rule.needs_scores else np.full(len(it.errors), np.nan)
    rng = np.random.default_rng([it.seed, it.iteration, PHASES["select"]])
    picked = rule.select(scores, it.context, rng)
    is_own = own is not None and (cand.label, rule.get_params()) == own
    return {
        "run": it.run,
        "seed": it.seed,
        "iteration": it.iteration,
        "rule": cand.label,
        "draw": cand.draw,
        "params": rule.get_params(),
        "states": len(it.errors),
        "selected": len(picked),
        **capture(it.errors, picked),
        "own_rule": is_own,
        "matches_run": bool(np.array_equal(np.sort(picked), np.flatnonzero(it.queried)))
        if is_own
        else None,
        "online_capture": it.online if is_own else None,
        "scores_source": it.scores_source if rule.needs_scores else "none",
    }


def expected_random(it: Replayed, alpha: float) -> dict[str, Any]:
    """Random querying's row in expectation: capture exactly 1 at k = ceil(alpha N)."""
    from dadagger.algorithm.selection import n_selected

    n = len(it.errors)
    k = n_selected(alpha, n)
    defined = k > 0 and float(np.sum(it.errors)) > 0
    return {
        "run": it.run,
        "seed": it.seed,
        "iteration": it.iteration,
        "draw": None,
        "params": {"alpha": alpha},
        "states": n,
        "own_rule": False,
        "matches_run": None,
        "online_capture": None,
        "scores_source": "none",
        "rule": EXPECTED,
        "selected": k,
        "selected_share": k / n,
        "error_share": k / n if defined else math.nan,
        "capture": 1.0 if defined else math.nan,
        "random_sd": random_sd(it.errors, k),
        "ceiling": capture(it.errors, np.arange(k))["ceiling"],
    }


def screen(
    paths: Sequence[Path],
    *,
    methods: Sequence[str] | None = None,
    overrides: dict[str, Any] | None = None,
    draws: int = 5,
    echo: Callable[[str], None] | None = None,
) -> Screen:
    """Screen ``methods`` (None: every built-in rule and the run's own) on the recorded
    roll-outs of the runs in ``paths`` (runs of one configuration, or a sweep directory of
    them). ``overrides``: config keys that replace the run's for every rule (alpha, threshold,
    rule_kwargs, members, expert); ``draws``: random querying's draws besides its
    expectation."""
    overrides = dict(overrides or {})
    if draws < 0:
        raise UserError(f"--random-draws must be >= 0, got {draws}")
    runs = find_runs(paths)
    configs = {p: read_config(p) for p in runs}
    cfg = one_configuration(configs)
    if (
        "members" in overrides
        and cfg.uncertainty != "dropout"
        and overrides["members"] != cfg.members
    ):
        raise UserError(
            f"--members: the run's {cfg.uncertainty} has {cfg.members} members, fixed by its nets"
        )
    chosen, notes = candidates(cfg, methods, overrides=overrides, draws=draws)
    if not chosen:
        raise UserError("--methods: no rule to screen")
    alpha = float(overrides.get("alpha", cfg.alpha))
    members = int(overrides.get("members", cfg.members))
    spec = overrides.get("expert", cfg.expert)
    own = _own_rule(cfg, overrides)
    rows: list[dict[str, Any]] = []
    gaps: list[float] = []
    failed, episodes, unknown = 0, 0, 0  # how the roll-outs ended (for the failure rules)
    with _opened_expert(spec, cfg) as expert:
        for path in runs:
            run_cfg = configs[path]
            for it, gap in replay(
                path,
                run_cfg,
                expert,
                members=members,
                needs_scores=any(c.rule.needs_scores for c in chosen),
            ):
                if gap > LABEL_TOLERANCE and spec == cfg.expert:
                    raise UserError(
                        f"--expert {spec}: answers {path.name}'s iteration {it.iteration} "
                        f"otherwise than it labelled (up to {gap:.3g} of the action range): the "
                        "screen needs an expert that answers the same again (deterministic); "
                        "give another with --expert"
                    )
                gaps.append(gap)
                rows.append(expected_random(it, alpha))
                rows += [measure(it, c, own) for c in chosen]
                ends = it.context.episode_ends()
                failed, episodes = failed + int(ends.failed.sum()), episodes + len(ends.failed)
                unknown += 0 if it.successes_recorded else len(ends.failed)
            if echo:
                echo(f"{path}: replayed")
    notes.append(
        f"episode ends: {failed} of {episodes} roll-out episodes failed (terminated without "
        "success; a time limit's end is none)"
        + (
            f"; {unknown} were recorded before successes were, so a terminated one counts as failed"
            if unknown
            else ""
        )
    )
    return Screen(rows, notes, cfg, [p.name for p in runs], spec, max(gaps, default=0.0))


def _own_rule(cfg: RunConfig, overrides: dict[str, Any]) -> tuple[str, dict[str, Any]] | None:
    """The run's own rule (its method and parameters), unless other scores replace its own."""
    if overrides.get("members", cfg.members) != cfg.members:
        return None
    return cfg.method, rules.from_config(cfg.part(RuleConfig)).get_params()


@contextlib.contextmanager
def _opened_expert(spec: str, cfg: RunConfig) -> Iterator[Any]:
    """The expert as the loop opens it (its own process, killed if it hangs; first, as a user's
    expert module may register the env), checked against the env's action space."""
    from dadagger.envs import make_env
    from dadagger.experts import CheckedExpert, open_expert

    if spec.startswith("remote"):
        raise UserError(
            f"--expert {spec}: the screen asks about every recorded state offline; it needs a "
            "programmatic expert (give one with --expert)"
        )
    raw = open_expert(
        spec, timeout=cfg.expert_timeout, threads=cfg.threads, trust_pickle=cfg.trust_pickle
    )
    try:
        env = make_env(cfg.env, **cfg.env_kwargs)
        space = env.action_space
        env.close()
        yield CheckedExpert(raw, space, spec=spec)
    finally:
        close = getattr(raw, "close", None)
        if callable(close):
            close()
