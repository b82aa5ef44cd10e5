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

import csv
import functools
import io
import json
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dadagger import rules
from dadagger.atomic import atomic_write_bytes
from dadagger.config import EXTENDABLE_KEYS, RunConfig
from dadagger.errors import UserError
from dadagger.experiments import stats
from dadagger.experiments.text import md_table, num, pm

LABELLED_LIMIT = 20_000  # the loop's: novelty measures against at most this many labelled states
# A re-asked label further than this (in units of the action range) from the one the run
# recorded is another answer: the expert is not deterministic, and its diagnostic answers
# would not be the run's.
LABEL_TOLERANCE = 1e-4
SCORE_RTOL = 1e-5  # recomputed scores this close to the recorded ones reproduce them
EXPECTED = "random (expectation)"
COLUMNS = [
    "run",
    "seed",
    "iteration",
    "rule",
    "draw",
    "params",
    "states",
    "selected",
    "selected_share",
    "error_share",
    "capture",
    "random_sd",
    "own_rule",
    "matches_run",
    "online_capture",
    "scores_source",
]
SUMMARY_COLUMNS = [
    "rule",
    "params",
    "runs",
    "iterations",
    "capture_mean",
    "capture_se",
    "se_level",
    "random_sd",
    "selected_share_mean",
    "error_share_mean",
]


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


@dataclass(frozen=True)
class Screen:
    """A screen's result: ``rows`` (one per run, iteration and rule), ``summary`` (one per rule)
    and ``notes`` (what the markdown says besides the tables)."""

    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    notes: list[str]
    config: RunConfig
    runs: list[str]


def capture(errors: np.ndarray, picked: np.ndarray) -> dict[str, float]:
    """What a selection ``picked`` holds of the errors ``(N,)``: ``selected_share`` (k / N),
    ``error_share`` (the selected errors' sum over the total), ``capture`` (their ratio: 1 for
    random querying in expectation) and ``random_sd``, the exact standard deviation of random
    querying's capture at the same k on these errors (k drawn without replacement); NaN where
    undefined (no error at all, or nothing selected).

    Examples:
        >>> errors = np.array([0.0, 0.0, 1.0, 3.0])
        >>> {k: round(v, 3) for k, v in capture(errors, np.array([3])).items()}
        {'selected_share': 0.25, 'error_share': 0.75, 'capture': 3.0, 'random_sd': 1.225}
    """
    n, k, total = len(errors), len(picked), float(np.sum(errors))
    share = k / n if n else math.nan
    if total <= 0 or k == 0:
        return {
            "selected_share": share,
            "error_share": math.nan if total <= 0 else 0.0,
            "capture": math.nan,
            "random_sd": math.nan,
        }
    error_share = float(np.sum(errors[picked])) / total
    return {
        "selected_share": share,
        "error_share": error_share,
        "capture": error_share / share,
        "random_sd": random_sd(errors, k),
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
        return rules.from_config(cfg.replace(method=method, rule_kwargs=kwargs, **keys))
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

    from dadagger.data import DatasetStore
    from dadagger.envs import make_env
    from dadagger.learner import Learner
    from dadagger.rundir import RunDir

    torch.set_num_threads(cfg.threads)  # the run's: its scores then come back bitwise
    env = make_env(cfg.env, **cfg.env_kwargs)
    spaces = env.observation_space, env.action_space
    env.close()
    learner = Learner(cfg.replace(device="cpu", members=members), *spaces)
    run_dir = RunDir(path)  # its lock: a run is not screened while it writes
    try:
        state = run_dir.read_state() or {}
        entries = sorted(
            (e for e in state.get("rollouts", []) if 1 <= e["iteration"] <= state["completed"]),
            key=lambda e: e["iteration"],
        )
        if not entries:
            raise UserError(f"{path}: no recorded roll-out of an iteration >= 1 yet")
        store = DatasetStore(run_dir.dataset_path)
        labelled = np.asarray(store["iteration"][: state["dataset_rows"]])
        online = {r["iteration"]: r.get("error_capture") for r in state["metrics"]}
        metrics = {r["iteration"]: r for r in state["metrics"]}
        past: list[np.ndarray] = []
        for entry in entries:
            i = entry["iteration"]
            rec = _load_rollout(run_dir, entry)
            learner.net.load_state_dict(run_dir.load_checkpoint(_checkpoint(state, i - 1, path)))
            errors, gap = _errors(learner.coding, expert, rec)
            recorded_ok = members == cfg.members
            scores, source = _scores(learner, rec, cfg.seed, i, needs_scores, recorded_ok)
            context = _context(learner, rec, store, int(np.sum(labelled < i)), past, i)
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
                    online=None if online.get(i) is None else online[i] / share,
                    scores_source=source,
                ),
                gap,
            )
            if len(scores) and np.isfinite(scores).all():
                past.append(scores)
    finally:
        run_dir.close()


def _checkpoint(state: dict, iteration: int, path: Path) -> dict:
    name = f"iter_{iteration:04d}.pt"
    found = [e for e in state["checkpoints"] if Path(e["file"]).name == name]
    if not found:
        raise UserError(
            f"{path}: no checkpoint {name} in state.json (the learner of iteration "
            f"{iteration + 1}'s roll-out)"
        )
    return found[-1]


def _load_rollout(run_dir: Any, entry: dict) -> dict[str, np.ndarray]:
    from dadagger.rundir import sha256_file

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

    from dadagger.loop import PHASES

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
    from dadagger.loop import PHASES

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
    from dadagger.selection import n_selected

    n = len(it.errors)
    k = n_selected(alpha, n)
    defined = k > 0 and float(np.sum(it.errors)) > 0
    return {
        "run": it.run,
        "seed": it.seed,
        "iteration": it.iteration,
        "rule": EXPECTED,
        "draw": None,
        "params": {"alpha": alpha},
        "states": n,
        "selected": k,
        "selected_share": k / n,
        "error_share": k / n if defined else math.nan,
        "capture": 1.0 if defined else math.nan,
        "random_sd": random_sd(it.errors, k),
        "own_rule": False,
        "matches_run": None,
        "online_capture": None,
        "scores_source": "none",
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
            if echo:
                echo(f"{path}: replayed")
    notes += _notes(rows, gaps, spec, cfg)
    return Screen(rows, summarise(rows), notes, cfg, [p.name for p in runs])


def _own_rule(cfg: RunConfig, overrides: dict[str, Any]) -> tuple[str, dict[str, Any]] | None:
    """The run's own rule (its method and parameters), unless other scores replace its own."""
    if overrides.get("members", cfg.members) != cfg.members:
        return None
    return cfg.method, rules.from_config(cfg).get_params()


class _opened_expert:
    """The expert as the loop opens it (its own process, killed if it hangs), checked."""

    def __init__(self, spec: str, cfg: RunConfig) -> None:
        self.spec, self.cfg = spec, cfg

    def __enter__(self) -> Any:
        from dadagger.envs import make_env
        from dadagger.experts import CheckedExpert, open_expert

        if self.spec.startswith("remote"):
            raise UserError(
                f"--expert {self.spec}: the screen asks about every recorded state offline; it "
                "needs a programmatic expert (give one with --expert)"
            )
        self.raw = open_expert(
            self.spec,
            timeout=self.cfg.expert_timeout,
            threads=self.cfg.threads,
            trust_pickle=self.cfg.trust_pickle,
        )
        env = make_env(self.cfg.env, **self.cfg.env_kwargs)
        try:
            return CheckedExpert(self.raw, env.action_space, spec=self.spec)
        finally:
            env.close()

    def __exit__(self, *_: object) -> None:
        close = getattr(self.raw, "close", None)
        if callable(close):
            close()


def _notes(rows: list[dict], gaps: list[float], spec: str, cfg: RunConfig) -> list[str]:
    sources = sorted({r["scores_source"] for r in rows if r["scores_source"] != "none"})
    own = [r for r in rows if r["own_rule"]]
    notes = [f"scores: {', '.join(sources)}"] if sources else []
    notes.append(
        f"expert {spec}: re-asked about the states the run queried, it answered within "
        f"{max(gaps, default=0.0):.2g} of the action range of the labels the run recorded"
    )
    if own:
        same = sum(bool(r["matches_run"]) for r in own)
        notes.append(
            f"the run's own rule ({cfg.method}): the screen reproduced its selection in {same} of "
            f"{len(own)} iterations"
        )
        online = [
            (r["online_capture"], r["capture"]) for r in own if r["online_capture"] is not None
        ]
        if online:
            gap = max(abs(a - b) for a, b in online if not (math.isnan(a) or math.isnan(b)))
            notes.append(
                f"its online capture (error_capture / share queried, diagnose_missed) against the "
                f"screen's: largest difference {gap:.2g} over {len(online)} iterations"
            )
    return notes


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per rule (and per random draw, and random's draws together): the mean capture
    over iterations (over runs of those means, with 2 or more runs), its standard error
    (seed-level: over the runs' means; iteration-level with one run), random's exact standard
    deviation at the rule's selection sizes, and the mean shares."""
    groups: dict[tuple[str, int | None], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["rule"], r["draw"]), []).append(r)
    out = [_summary(label, draw, group) for (label, draw), group in groups.items()]
    draws = [s for s in out if s["draw"] is not None]
    if len(draws) > 1:
        means = [s["capture_mean"] for s in draws]
        out.append(
            {
                **draws[0],
                "rule": f"random ({len(draws)} draws)",
                "draw": None,
                "capture_mean": float(np.mean(means)),
                "capture_se": float(np.std(means, ddof=1)),
                "se_level": f"s.d. over {len(draws)} draws",
                "draw_min": min(means),
                "draw_max": max(means),
            }
        )
    return out


def _summary(label: str, draw: int | None, group: list[dict]) -> dict[str, Any]:
    by_run: dict[str, list[dict]] = {}
    for r in group:
        by_run.setdefault(r["run"], []).append(r)
    means, variances, captures = [], [], []
    for run_rows in by_run.values():
        c = np.array([r["capture"] for r in run_rows], float)
        sd = np.array([r["random_sd"] for r in run_rows], float)
        ok = ~np.isnan(c)
        captures += c[ok].tolist()
        means.append(float(np.mean(c[ok])) if ok.any() else math.nan)
        variances.append(float(np.sum(sd[ok] ** 2)) / max(int(ok.sum()), 1) ** 2)
    known = [m for m in means if not math.isnan(m)]
    if label == EXPECTED:
        se, level = 0.0, "exact"
    elif len(by_run) > 1:
        se, level = stats.se(known), "seed"
    else:
        se, level = stats.se(captures), "iteration"
    return {
        "rule": label if draw is None else f"random (draw {draw})",
        "draw": draw,
        "params": group[0]["params"],
        "runs": len(by_run),
        "iterations": len(captures),
        "capture_mean": float(np.mean(known)) if known else math.nan,
        "capture_se": se,
        "se_level": level,
        "random_sd": math.sqrt(sum(variances)) / len(variances),
        "selected_share_mean": float(np.mean([r["selected_share"] for r in group])),
        "error_share_mean": float(np.nanmean([r["error_share"] for r in group]))
        if any(not math.isnan(r["error_share"]) for r in group)
        else math.nan,
    }


def write_screen(result: Screen, out: Path) -> list[Path]:
    """``screen.csv`` (every row), ``screen_summary.csv``, ``screen.md`` and ``screen.png``
    (capture by iteration per rule) in ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "screen.csv", out / "screen_summary.csv", out / "screen.md", out / "screen.png"]
    atomic_write_bytes(paths[0], _csv(result.rows, COLUMNS).encode())
    atomic_write_bytes(paths[1], _csv(result.summary, SUMMARY_COLUMNS).encode())
    atomic_write_bytes(paths[2], markdown(result).encode())
    plot(result, paths[3])
    return paths


def _csv(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row.get(k)) for k in columns})
    return buf.getvalue()


def _cell(x: Any) -> str:
    if isinstance(x, dict):
        return json.dumps(x, sort_keys=True)
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    if isinstance(x, bool):
        return str(x).lower()
    return f"{x:.6g}" if isinstance(x, float) else str(x)


def summary_table(result: Screen) -> list[str]:
    """The summary as a markdown table (random's single draws left to the CSV)."""
    body = []
    for s in result.summary:
        if s["draw"] is not None and len([t for t in result.summary if t["draw"] is not None]) > 1:
            continue
        spread = (
            f" (draws {num(s['draw_min'], 3)} to {num(s['draw_max'], 3)})"
            if "draw_min" in s
            else ""
        )
        body.append(
            [
                s["rule"],
                pm(s["capture_mean"], s["capture_se"], 3) + spread,
                s["se_level"],
                num(s["random_sd"], 3),
                num(100 * s["selected_share_mean"], 1),
                str(s["iterations"]),
            ]
        )
    return md_table(
        ["rule", "capture (mean ± s.e.)", "± is", "random s.d.", "% selected", "iterations"], body
    )


def markdown(result: Screen) -> str:
    cfg, rows = result.config, result.rows
    iterations = sorted({r["iteration"] for r in rows})
    states = np.mean([r["states"] for r in rows if r["rule"] == EXPECTED])
    lines = [
        f"# Replay screen: {cfg.env}, roll-outs of `{cfg.method}` (alpha {cfg.alpha:g})",
        "",
        f"Runs: {', '.join(result.runs)} (seeds "
        f"{', '.join(str(s) for s in sorted({r['seed'] for r in rows}))}); iterations "
        f"{iterations[0]}-{iterations[-1]}, {states:,.0f} recorded states an iteration on average. "
        "The expert was asked about every state (diagnostic answers, never learnt from); the "
        "learner that drove iteration i is iteration i-1's checkpoint, and each rule selected "
        "on the same states with the same rng as the run's own rule.",
        "",
        "**Capture** = the share of the learner's total action error (distance to the expert's "
        "action in units of the action range) held by the selected states, over the share of "
        "states selected: random querying's is 1 in expectation; above 1, the rule selects the "
        "states the learner gets wrong more than chance does. ± is the standard error named in "
        "the column after it: seed-level (over the runs' mean captures) with 2 or more runs, "
        "iteration-level (over the iterations' captures) with one. **random s.d.**: the exact "
        "standard deviation of random querying's mean capture at the rule's selection sizes on "
        "these same states; a mean more than 2 of them from 1 is outside random's spread here "
        "(conditional on these states: a screen, not the benchmark's test).",
        "",
        *summary_table(result),
        "",
        "## Capture by iteration (mean over runs)",
        "",
        *_by_iteration(result, iterations),
        "",
        "## Notes",
        "",
        *[f"- {n}" for n in result.notes],
        "",
    ]
    return "\n".join(lines)


def _by_iteration(result: Screen, iterations: list[int]) -> list[str]:
    body = []
    for label, per in _curves(result).items():
        body.append([label, *(num(per.get(i), 3) for i in iterations)])
    return md_table(["rule", *map(str, iterations)], body)


def _curves(result: Screen) -> dict[str, dict[int, float]]:
    """Per rule (random's first draw standing for its draws), the mean capture over runs at
    each iteration."""
    cells: dict[str, dict[int, list[float]]] = {}
    for r in result.rows:
        if r["draw"] not in (None, 0) or math.isnan(r["capture"]):
            continue
        label = r["rule"] if r["draw"] is None else "random (draw 0)"
        cells.setdefault(label, {}).setdefault(r["iteration"], []).append(r["capture"])
    return {k: {i: float(np.mean(v)) for i, v in per.items()} for k, per in cells.items()}


def plot(result: Screen, path: Path) -> None:
    """Capture against iteration, one line per rule (means over runs), with random's
    expectation (1) and its exact ±2 s.d. band at alpha."""
    from dadagger.experiments.figures import _colours, _new_figure

    fig = _new_figure((8.5, 4.6))
    ax = fig.subplots()
    band: dict[int, list[float]] = {}
    for r in result.rows:
        if r["rule"] == EXPECTED and not math.isnan(r["random_sd"]):
            band.setdefault(r["iteration"], []).append(r["random_sd"])
    x = sorted(band)
    sd = np.array([math.sqrt(sum(v * v for v in band[i])) / len(band[i]) for i in x])
    ax.fill_between(
        x, 1 - 2 * sd, 1 + 2 * sd, color="grey", alpha=0.2, lw=0, label="random: 1 ± 2 s.d."
    )
    curves = {k: v for k, v in _curves(result).items() if k != EXPECTED}
    colours = _colours(len(curves))
    for j, (label, per) in enumerate(curves.items()):
        its = sorted(per)
        ax.plot(its, [per[i] for i in its], marker="o", lw=1.4, color=colours(j), label=label)
    ax.axhline(1.0, color="black", ls="--", lw=1)
    ax.set_xticks(x)
    ax.set(
        xlabel="iteration",
        ylabel="capture (error share / selected share)",
        title=f"Replay screen: {result.config.env}, {len(result.runs)} run(s)",
    )
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
