"""Label efficiency: the expert labels a configuration needs to reach a share of the expert's
return, the area under its return-versus-labels curve, and the rules compared at equal labels.

Pure functions of run records (``records.Configuration``); ``DEFINITION`` is the report's text of
exactly what is computed.
"""

from __future__ import annotations

import numpy as np

from dadagger.experiments import records
from dadagger.experiments.records import (
    DAGGER,
    RANDOM,
    Configuration,
    counterpart_key,
    display_names,
)
from dadagger.experiments.stats import TEST_RULE, se, versus
from dadagger.experiments.text import md_table, pm, se_header

LEVELS = (80, 90, 95)  # % of the expert's return
POINTS = 3  # label counts of the equal-labels table, evenly from the start sets to the horizon
# The label-efficiency benchmark's goals for the recommended rule (issue #11), checked per env:
# reach GOAL_LEVEL% of the expert with at most these shares of random's and DAgger's labels;
# end at DAGGER_RETURN_SHARE of DAgger's final return with at most DAGGER_LABEL_SHARE of its labels.
GOAL_LEVEL = 90
GOAL_VS = {"random": 0.7, "DAgger": 0.2}
DAGGER_RETURN_SHARE, DAGGER_LABEL_SHARE = 0.95, 0.10

DEFINITION = f"""\
- *labels*: cumulative expert labels (`cumulative_queries`, the start set included) at each
  evaluated iteration; a run's *curve* is its evaluation return against them, linear between
  evaluations and held at the first evaluation's return from 0 labels up to it (the start set is
  the same for every rule of a seed, so that part shifts no comparison).
- *labels to X%*: labels at the first evaluation whose return is at or above X% of the expert's
  return; *stays*: labels at the evaluation from which every later one is at or above it.
  Means ± s.e. over seeds, given only where every seed gets there; (k/n): seeds that do.
- *AUC*: the trapezoid area under the curve from 0 to the env's *horizon*, divided by
  expert return × horizon (1.0: the expert's return from the first label on). The horizon is
  `report.label_horizon` of sweep.yaml where given, else the smallest final label count of the
  env's finished runs, so every run's curve reaches it; a run that ends before a given horizon
  has no AUC.
- *at equal labels*: each run's curve read at a few label counts, from the largest start set of
  the env to its horizon; mean ± s.e. over seeds. Each rule is compared with the random-querying
  configuration at the same α and the DAgger configuration that differ from it only in the
  rule; {TEST_RULE}. DAgger's evaluations lie hundreds of labels apart, so its value between
  two of them is their interpolation, not a measurement (label_efficiency.png draws its points).
"""
_UNPAIRED = f"""Each rule is compared with the random-querying
  configuration at the same α and the DAgger configuration that differ from it only in the
  rule; {TEST_RULE}."""
assert _UNPAIRED in DEFINITION
# where the report uses the paired test (report: {test: paired}), its verdicts are the only ones
DEFINITION_PAIRED = DEFINITION.replace(
    _UNPAIRED,
    "Descriptive: the verdicts (AUC against random\n  querying) are the paired test's, below.",
)


# --- one run (pure) ---------------------------------------------------------------------


def return_curve(run: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(labels, returns)`` of the run's evaluated iterations, in iteration order."""
    rows = [m for m in run["metrics"] if m.get("eval_return_mean") is not None]
    return (
        np.array([m["cumulative_queries"] for m in rows], dtype=float),
        np.array([m["eval_return_mean"] for m in rows], dtype=float),
    )


def labels_to_reach(
    labels: np.ndarray, returns: np.ndarray, line: float
) -> tuple[float | None, float | None]:
    """``(first, stays)``: labels at the first evaluation at or above ``line``, and at the one
    from which every later evaluation is (None: never).

    Examples:
        >>> labels_to_reach(np.array([10., 20., 30., 40.]), np.array([1., 5., 2., 6.]), 5.0)
        (20.0, 40.0)
    """
    above = returns >= line
    if not above.any():
        return None, None
    first = float(labels[int(np.argmax(above))])
    if not above[-1]:
        return first, None
    below = np.flatnonzero(~above)
    return first, float(labels[below[-1] + 1 if len(below) else 0])


def _upto(
    labels: np.ndarray, returns: np.ndarray, x: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The curve from 0 labels to ``x`` as points (None: the run ends before ``x``)."""
    if not len(labels) or labels[-1] < x:
        return None
    keep = labels <= x
    xs, ys = list(labels[keep]), list(returns[keep])
    if not xs:  # x lies before the first evaluation: the flat start
        return np.array([0.0, x]), np.array([returns[0]] * 2)
    if xs[-1] < x:  # interpolate into the segment that crosses x
        j = len(xs)
        t = (x - labels[j - 1]) / (labels[j] - labels[j - 1])
        xs.append(x)
        ys.append(returns[j - 1] + t * (returns[j] - returns[j - 1]))
    if xs[0] > 0:
        xs.insert(0, 0.0)
        ys.insert(0, ys[0])
    return np.array(xs), np.array(ys)


def value_at(labels: np.ndarray, returns: np.ndarray, x: float) -> float | None:
    """The curve at ``x`` labels (the latest evaluation where several share that count)."""
    points = _upto(labels, returns, x)
    return None if points is None else float(points[1][-1])


def auc_norm(
    labels: np.ndarray, returns: np.ndarray, horizon: float, expert: float
) -> float | None:
    """Trapezoid area under the curve over [0, horizon] / (expert × horizon).

    Examples:
        >>> auc_norm(np.array([10., 30.]), np.array([2., 6.]), 20.0, 10.0)  # (10·2 + 10·3) / 200
        0.25
    """
    points = _upto(labels, returns, horizon)
    if points is None or horizon <= 0:
        return None
    xs, ys = points
    return float(np.sum(np.diff(xs) * (ys[1:] + ys[:-1]) / 2)) / (expert * horizon)


def run_efficiency(run: dict, expert: float | None, horizon: float | None) -> dict:
    """The label-efficiency figures of one run, as runs.csv lists them (None where undefined:
    no positive expert return, or the run ends before the horizon)."""
    labels, returns = return_curve(run)
    out: dict = {}
    for level in LEVELS:
        first, stays = (
            labels_to_reach(labels, returns, expert * level / 100) if expert else (None, None)
        )
        out |= {f"labels_to_{level}pct_expert": first, f"labels_to_{level}pct_expert_stays": stays}
    out["auc_norm"] = auc_norm(labels, returns, horizon, expert) if expert and horizon else None
    return out


# --- configurations ---------------------------------------------------------------------


def horizons(confs: list[Configuration], given: dict[str, float]) -> dict[str, float]:
    """Per env: ``given`` (report.label_horizon) or the smallest final label count of its runs."""
    out: dict[str, float] = {}
    for c in confs:
        final = min(float(r["metrics"][-1]["cumulative_queries"]) for r in c.runs)
        out[c.env] = min(out.get(c.env, final), final)
    return out | {env: float(h) for env, h in given.items() if env in out}


def usable_expert(expert: float | None) -> float | None:
    """Shares of the expert's return are defined only where that return is positive."""
    return expert if expert is not None and expert > 0 else None


def efficiency(conf: Configuration, expert: float | None, horizon: float | None) -> dict:
    """summary.csv's label-efficiency columns of one configuration: per level the mean labels
    (first and stays), their s.e. and ``_seeds`` (how many seeds get there); ``auc_norm`` ±
    ``auc_norm_se``; ``label_horizon``. Means are empty unless every seed has the figure."""
    expert = usable_expert(expert)
    per_run = [run_efficiency(r, expert, horizon) for r in conf.runs]
    out: dict = {"label_horizon": horizon if expert else None}
    for col in per_run[0]:
        values = [p[col] for p in per_run]
        have = [v for v in values if v is not None]
        every = len(have) == len(values)
        out |= {
            col: float(np.mean(have)) if every else None,
            f"{col}_se": se(have) if every else None,
        }
        if col != "auc_norm":
            out[f"{col}_seeds"] = len(have)
    return out


def _at_labels(conf: Configuration, x: float) -> tuple[float | None, float | None]:
    values = [value_at(*return_curve(r), x) for r in conf.runs]
    have = [v for v in values if v is not None]
    if len(have) < len(values):
        return None, None
    return float(np.mean(have)), se(have)


def label_points(confs: list[Configuration], horizon: float) -> list[float]:
    """``POINTS`` label counts from the env's largest start set (first evaluation) to
    ``horizon``."""
    start = max(
        float(return_curve(r)[0][0]) for c in confs for r in c.runs if return_curve(r)[0].size
    )
    if horizon <= start:
        return [horizon]
    return sorted(
        {float(round(start + (horizon - start) * k / POINTS)) for k in range(1, POINTS + 1)}
    )


def mean_curve(
    conf: Configuration, n: int = 60
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(labels, mean, se)`` over seeds on ``n`` label counts that every seed's evaluations
    cover (from the largest first to the smallest last); None where that range is empty."""
    curves = [return_curve(r) for r in conf.runs]
    if any(not len(x) for x, _ in curves):
        return None
    lo, hi = max(x[0] for x, _ in curves), min(x[-1] for x, _ in curves)
    if hi <= lo:
        return None
    grid = np.linspace(lo, hi, n)
    values = np.array([[value_at(x, y, g) for g in grid] for x, y in curves])
    err = values.std(axis=0, ddof=1) / np.sqrt(len(curves)) if len(curves) > 1 else np.zeros(n)
    return grid, values.mean(axis=0), err


def iteration_points(
    conf: Configuration,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """``(labels, labels_se, mean, se)`` per evaluated iteration that every seed reached: the
    mean over seeds of the cumulative labels and of the return, each with its standard error
    (0 with one seed); None where a seed has no evaluation."""
    n = min(len(r["metrics"]) for r in conf.runs)
    rows = [r["metrics"][:n] for r in conf.runs]
    evaluated = [
        i for i in range(n) if all(run[i].get("eval_return_mean") is not None for run in rows)
    ]
    if not evaluated:
        return None
    labels = np.array([[run[i]["cumulative_queries"] for i in evaluated] for run in rows], float)
    returns = np.array([[run[i]["eval_return_mean"] for i in evaluated] for run in rows], float)

    def err(v: np.ndarray) -> np.ndarray:
        return v.std(axis=0, ddof=1) / np.sqrt(len(v)) if len(v) > 1 else np.zeros(v.shape[1])

    return labels.mean(axis=0), err(labels), returns.mean(axis=0), err(returns)


# --- markdown ---------------------------------------------------------------------------


def _cell(x: float | None, err: float | None, digits: int = 0) -> str:
    return pm(x, err, digits) or "–"


def _labels_cell(row: dict, level: int) -> str:
    col = f"labels_to_{level}pct_expert"
    parts = [
        f"{_cell(row[col], row[f'{col}_se'])} ({row[f'{col}_seeds']}/{row['seeds']})",
        f"stays {_cell(row[f'{col}_stays'], row[f'{col}_stays_se'])} "
        f"({row[f'{col}_stays_seeds']}/{row['seeds']})",
    ]
    return "; ".join(parts)


def _word(a: float | None, err_a: float | None, other: tuple | None) -> str:
    """``versus`` without its trailing preposition: above, below, within the noise, ..."""
    if other is None or a is None or other[0] is None:
        return "–"
    return versus(a, err_a, *other).removesuffix(" of").removesuffix(" with")


def _baselines(c: Configuration, keys: set[str]) -> list[tuple[str, str]]:
    """(name, key) of the random and DAgger configurations ``c`` is compared with, where run."""
    out = [
        (name, counterpart_key(c.config, method))
        for name, method in (("random", RANDOM), ("DAgger", DAGGER))
    ]
    return [(name, key) for name, key in out if key in keys and key != c.key]


def _name(c: Configuration, names: dict[str, str]) -> str:
    return names[c.key] + " *(recommended)*" * (c.config["method"] == records.RECOMMENDED)


def _efficiency_table(
    mine: list[Configuration],
    rows: dict[str, dict],
    names: dict[str, str],
    paired: dict[str, str] | None,
) -> list[str]:
    seeds = [rows[c.key]["seeds"] for c in mine]
    against = ("random",) if paired is not None else ("random", "DAgger")
    header = [
        "configuration",
        "seeds",
        *[se_header(f"labels to {lv}%", seeds) for lv in LEVELS],
        se_header("AUC", seeds),
        *[f"AUC vs {name}" for name in against],
    ]
    body = []
    for c in mine:
        r = rows[c.key]
        vs = dict.fromkeys(against, "")
        if paired is not None:
            vs["random"] = paired.get(c.key, "")
        for name, key in _baselines(c, set(rows)) if paired is None else []:
            vs[name] = _word(
                r["auc_norm"], r["auc_norm_se"], (rows[key]["auc_norm"], rows[key]["auc_norm_se"])
            )
        body.append(
            [
                _name(c, names),
                str(r["seeds"]),
                *[_labels_cell(r, lv) for lv in LEVELS],
                _cell(r["auc_norm"], r["auc_norm_se"], 3),
                *vs.values(),
            ]
        )
    return md_table(header, body)


def _equal_labels_table(
    mine: list[Configuration], horizon: float, names: dict[str, str], words: bool
) -> list[str]:
    points = label_points(mine, horizon)
    at = {c.key: [_at_labels(c, x) for x in points] for c in mine}
    body = []
    for c in mine:
        cells = []
        for k, (value, err) in enumerate(at[c.key]):
            vs = [
                f"{name}: {_word(value, err, at[key][k])}"
                for name, key in (_baselines(c, set(at)) if words else [])
            ]
            cells.append(
                _cell(value, err) + (f" ({'; '.join(vs)})" if vs and value is not None else "")
            )
        body.append([_name(c, names), *cells])
    seeds = [len(c.runs) for c in mine]
    return md_table(
        ["configuration", *[se_header(f"return at {x:,.0f} labels", seeds) for x in points]], body
    )


def _reach_goal(r: dict, base: dict, name: str) -> str:
    """Whether ``r`` reaches GOAL_LEVEL% with at most GOAL_VS[name] of ``base``'s labels. Where
    ``base`` gets there in no seed, each seed needs more than its final labels, so their mean
    bounds ``base``'s need below; where it gets there in some seeds only, it is undecided."""
    col, share = f"labels_to_{GOAL_LEVEL}pct_expert", GOAL_VS[name]
    mine, theirs = r[col], base[col]
    if mine is None:
        return "missed (not reached in every seed)"
    if theirs is not None:
        verdict = "met" if mine <= share * theirs else "missed"
        return f"{verdict} ({mine / theirs:.2f}x {name}'s {theirs:,.0f})"
    if base[f"{col}_seeds"]:
        return f"undecided ({name} gets there in {base[f'{col}_seeds']}/{base['seeds']} seeds)"
    bound = base["queries_mean"]
    verdict = "met" if mine <= share * bound else "undecided"
    return f"{verdict} ({name} gets there in no seed within its {bound:,.0f} labels)"


def _goal_lines(
    mine: list[Configuration],
    rows: dict[str, dict],
    names: dict[str, str],
    paired: dict[str, str] | None,
) -> list[str]:
    """The benchmark's goals, each recommended-rule configuration against its baselines."""
    out = []
    for c in mine:
        if c.config["method"] != records.RECOMMENDED:
            continue
        r, base = rows[c.key], dict(_baselines(c, set(rows)))
        parts = [
            f"{GOAL_LEVEL}% of the expert in {r[f'labels_to_{GOAL_LEVEL}pct_expert_seeds']}/"
            f"{r['seeds']} seeds"
        ]
        parts += [
            f"labels <= {GOAL_VS[name]}x {name}'s: {_reach_goal(r, rows[key], name)}"
            for name, key in base.items()
        ]
        if "random" in base:
            other = rows[base["random"]]
            word = (
                _word(r["auc_norm"], r["auc_norm_se"], (other["auc_norm"], other["auc_norm_se"]))
                if paired is None
                else paired.get(c.key, "–")
            )
            parts.append(f"AUC beats random's: {'met' if word == 'above' else 'missed'} ({word})")
        ret, lab = r["pct_of_dagger_return"], r["pct_of_dagger_queries"]  # report.summarise's
        if ret is not None and lab is not None and rows[base["DAgger"]]["final_return_mean"] > 0:
            ok = ret >= 100 * DAGGER_RETURN_SHARE and lab <= 100 * DAGGER_LABEL_SHARE
            parts.append(
                f"final return >= {DAGGER_RETURN_SHARE:.0%} of DAgger's with <= "
                f"{DAGGER_LABEL_SHARE:.0%} of its labels: {'met' if ok else 'missed'} "
                f"({ret:.0f}% with {lab:.1f}%)"
            )
        out.append(f"- **{names[c.key]}**: " + "; ".join(parts) + ".")
    if not out:
        return []
    return [
        "Goals for the recommended rule (means over seeds; the AUC test is the one above):",
        "",
        *out,
        "",
    ]


def markdown(
    confs: list[Configuration],
    rows: dict[str, dict],
    experts: dict[str, float],
    horizon: dict[str, float],
    figure: str | None,
    paired: dict[str, str] | None = None,
) -> list[str]:
    """The report's label-efficiency section; ``rows``: summary rows by configuration key.
    ``paired``: the paired, corrected test's AUC verdict against random by configuration key
    (``comparisons``), where the report uses that test: then it gives the only verdicts (none
    against DAgger, none at equal labels)."""
    envs = [env for env in dict.fromkeys(c.env for c in confs) if usable_expert(experts.get(env))]
    if not envs:
        return []
    definition = DEFINITION if paired is None else DEFINITION_PAIRED
    lines = ["## Label efficiency: return against expert labels", "", definition]
    lines += [f"![{figure}]({figure})", ""] if figure else []
    for env in envs:
        mine = [c for c in confs if c.env == env]
        names = display_names(mine)
        recommended = any(c.config["method"] == records.RECOMMENDED for c in mine)
        lines += [
            f"### {env}",
            "",
            f"Expert return {experts[env]:,.1f}; horizon {horizon[env]:,.0f} "
            "labels"
            + (
                "; *(recommended)*: the rule `dadagger methods` recommends." if recommended else "."
            ),
            "",
        ]
        lines += [*_efficiency_table(mine, rows, names, paired), ""]
        lines += [
            "Return at equal labels, mean ± s.e. over seeds"
            + (
                ", against random querying at the same α and against DAgger at the same label "
                "count:"
                if paired is None
                else ":"
            ),
            "",
        ]
        lines += [*_equal_labels_table(mine, horizon[env], names, paired is None), ""]
        lines += _goal_lines(mine, rows, names, paired)
    return lines
