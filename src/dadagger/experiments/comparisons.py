"""The benchmark's test: every rule against random querying, paired by seed, corrected for the
number of comparisons (``report: {test: paired}`` in sweep.yaml).

Runs of one seed share their start set and its fit, so the unit is a seed's difference of a
measure between a configuration and the random-querying configuration it differs from only in
the rule (same env, alpha and everything else). Each comparison is a paired t-test
(``stats.paired``); Holm's method over all the report's comparisons keeps the chance of any false
"above" or "below" among them at ``stats.ALPHA``. A random configuration with another ``stream``
(``rule_kwargs: {stream: 1}``) is compared with random's own draw the same way: an A/A
comparison, whose every "above" or "below" is a false positive, so the report measures its own
false-positive rate. Pure functions of run records, like the rest of the report.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dadagger.experiments import efficiency
from dadagger.experiments.records import (
    DAGGER,
    RANDOM,
    Configuration,
    counterpart_key,
    display_names,
    group_key,
)
from dadagger.experiments.stats import ALPHA, POWER, Paired, corrected, detectable, paired
from dadagger.experiments.text import md_table, num

# Measures of one run, each where the run has it (None: not defined here)
Measure = Callable[[dict, float | None, float | None], float | None]


def _final(key: str) -> Measure:
    def measure(run: dict, expert: float | None, horizon: float | None) -> float | None:
        rows = [m for m in run["metrics"] if m.get(key) is not None]
        return float(rows[-1][key]) if rows else None

    return measure


def _auc(run: dict, expert: float | None, horizon: float | None) -> float | None:
    return efficiency.run_efficiency(run, efficiency.usable_expert(expert), horizon)["auc_norm"]


def _capture(run: dict, expert: float | None, horizon: float | None) -> float | None:
    """The run's mean error capture over its iterations, over the share of states it queried
    (random's is 1 in expectation; ``diagnose_missed`` runs only)."""
    ratios = [
        m["error_capture"] / (m["queries"] / m["visited_states"])
        for m in run["metrics"][1:]
        if m.get("error_capture") is not None and m["queries"] and m["visited_states"]
    ]
    return float(np.mean(ratios)) if ratios else None


def _oneshot(run: dict, expert: float | None, horizon: float | None) -> float | None:
    shot = run.get("oneshot") or {}
    value = shot.get("test_return_mean", shot.get("eval_return_mean"))
    return None if value is None else float(value)


def _shot(labels: int, key: str) -> Measure:
    def measure(run: dict, expert: float | None, horizon: float | None) -> float | None:
        value = next((s[key] for s in run.get("shots") or [] if s["labels"] == labels), None)
        return None if value is None else float(value)

    return measure


MEASURES: dict[str, Measure] = {
    "AUC": _auc,
    "final return": _final("eval_return_mean"),
    "final success": _final("eval_success_rate"),
    "one-shot return": _oneshot,
    "error capture": _capture,
}


def measures(confs: list[Configuration]) -> dict[str, Measure]:
    """``MEASURES``, and the one-shot return and success at each label count of
    ``oneshot_labels`` that a run reached (the benchmark's primary measure), first."""
    counts = sorted({s["labels"] for c in confs for r in c.runs for s in r.get("shots") or []})
    shots = {
        f"one-shot {what} at {n:,} labels": _shot(n, f"eval_{key}")
        for n in counts
        for what, key in (("return", "return_mean"), ("success", "success_rate"))
    }
    return shots | MEASURES


DEFINITION = f"""\
Each configuration against the random-querying configuration that differs from it only in the
rule (same env and alpha), **paired by seed**: the runs of one seed share their start set, so a
seed's difference is the unit. *difference*: the mean over seeds of (configuration minus random) ±
its standard error; *p*: the paired t-test's two-sided p-value; *Holm p*: adjusted by Holm's
step-down method over all {{m}} comparisons of this report, so that the chance of any false
"above" or "below" among them is at most {ALPHA:g}. A verdict is *above* or *below* where the
Holm p is at most {ALPHA:g}, else *within the noise*. The measures: *AUC* (label efficiency's
area, below), *final return* and *final success* (the last evaluation), *one-shot return at N
labels* (a fresh learner fitted once on the first N labels the run bought, in the order its rule
wanted them, `oneshot_labels`: datasets compared at equal labels, whatever the refits before),
*one-shot return* (the same on the run's final dataset, `oneshot`), *error capture* (the share of
the learner's action error the selected states hold over the share selected, averaged over
iterations; random's is 1 in expectation; `diagnose_missed` runs). *detectable*: the smallest
mean difference this test finds with probability {POWER:g} at Holm's strictest threshold, from
the spread of the per-seed differences of that env and measure. A configuration of random with
another `stream` against random's own draw is an **A/A comparison**: any verdict but "within
the noise" there is a false positive."""


@dataclass(frozen=True)
class Comparison:
    """``conf`` against ``baseline`` on ``measure``, its test ``result`` (Holm-adjusted once the
    family is known); ``aa``: an A/A comparison (random against random)."""

    env: str
    conf: Configuration
    baseline: Configuration
    measure: str
    result: Paired
    aa: bool


def _baseline_key(c: Configuration) -> str | None:
    """The key of the random configuration ``c`` is compared with (None: none, e.g. DAgger)."""
    method = c.config["method"]
    if method == DAGGER:
        return None
    if method == RANDOM:
        stream = (c.config.get("rule_kwargs") or {}).get("stream", 0)
        return group_key({**c.config, "rule_kwargs": {}}) if stream else None
    return counterpart_key(c.config, RANDOM)


def _per_seed(c: Configuration, measure: Measure, expert, horizon) -> dict[int, float]:
    values = {r["config"]["seed"]: measure(r, expert, horizon) for r in c.runs}
    return {s: v for s, v in values.items() if v is not None and not math.isnan(v)}


def compare(
    confs: list[Configuration], experts: dict[str, float], horizon: dict[str, float]
) -> list[Comparison]:
    """Every configuration against its random baseline on every measure both have over at least
    two common seeds, Holm-corrected over the whole family."""
    by_key, family = {c.key: c for c in confs}, measures(confs)
    found = []
    for c in confs:
        base = by_key.get(_baseline_key(c) or "")
        if base is None:
            continue
        for name, measure in family.items():
            args = (experts.get(c.env), horizon.get(c.env))
            mine, theirs = _per_seed(c, measure, *args), _per_seed(base, measure, *args)
            if len(set(mine) & set(theirs)) >= 2:
                aa = c.config["method"] == RANDOM
                found.append(Comparison(c.env, c, base, name, paired(mine, theirs), aa))
    adjusted = corrected([f.result for f in found])
    return [
        Comparison(f.env, f.conf, f.baseline, f.measure, r, f.aa)
        for f, r in zip(found, adjusted, strict=True)
    ]


def smallest_detectable(found: list[Comparison]) -> dict[tuple[str, str], float]:
    """Per (env, measure): ``stats.detectable`` from the root mean square of the per-seed
    differences' standard deviations, the median seed count and the family's size."""
    out = {}
    for env, measure in dict.fromkeys((f.env, f.measure) for f in found):
        mine = [f.result for f in found if (f.env, f.measure) == (env, measure)]
        sds = [r.se * math.sqrt(r.n) for r in mine if not math.isnan(r.se)]
        if sds:
            sd = math.sqrt(float(np.mean(np.square(sds))))
            n = int(np.median([r.n for r in mine]))
            out[(env, measure)] = detectable(sd, n, len(found))
    return out


def false_positive_rate(found: list[Comparison]) -> tuple[int, int]:
    """(A/A comparisons called above or below, A/A comparisons)."""
    aa = [f for f in found if f.aa]
    return sum(f.result.verdict() != "within the noise" for f in aa), len(aa)


COLUMNS = [
    "env",
    "configuration",
    "baseline",
    "measure",
    "aa",
    "seeds",
    "difference",
    "difference_se",
    "p",
    "p_holm",
    "verdict",
    "detectable",
]


def rows(found: list[Comparison]) -> list[dict]:
    """comparisons.csv: one row per comparison."""
    small = smallest_detectable(found)
    return [
        {
            "env": f.env,
            "configuration": f.conf.label,
            "baseline": f.baseline.label,
            "measure": f.measure,
            "aa": f.aa,
            "seeds": f.result.n,
            "difference": f.result.mean,
            "difference_se": f.result.se,
            "p": f.result.p,
            "p_holm": f.result.p_holm,
            "verdict": f.result.verdict(),
            "detectable": small.get((f.env, f.measure)),
        }
        for f in found
    ]


def _digits(measure: str) -> int:
    return 0 if "return" in measure else 2 if "success" in measure else 3


def markdown(found: list[Comparison]) -> list[str]:
    """The report's section of the paired, corrected comparisons (empty: none)."""
    if not found:
        return []
    lines = [
        "## Against random querying: paired by seed, Holm-corrected (also in comparisons.csv)",
        "",
        DEFINITION.format(m=len(found)),
        "",
    ]
    wrong, total = false_positive_rate(found)
    if total:
        lines += [
            f"A/A: {wrong} of {total} comparisons of random against random called a difference "
            f"(each is a false positive; the test allows at most {ALPHA:g} for any in the "
            "family).",
            "",
        ]
    small = smallest_detectable(found)
    for env in dict.fromkeys(f.env for f in found):
        mine = [f for f in found if f.env == env]
        names = display_names(list({f.conf.key: f.conf for f in mine}.values()))
        body = [
            [
                names[f.conf.key] + " *(A/A)*" * f.aa,
                f.measure,
                str(f.result.n),
                f"{num(f.result.mean, _digits(f.measure))} ± "
                f"{num(f.result.se, _digits(f.measure))}",
                f"{f.result.p:.3g}",
                f"{f.result.p_holm:.3g}" if f.result.p_holm is not None else "",
                f.result.verdict(),
            ]
            for f in mine
        ]
        lines += [f"### {env}", ""]
        lines += md_table(
            ["configuration", "measure", "seeds", "difference", "p", "Holm p", "verdict"], body
        )
        lines += [
            "",
            "Smallest detectable difference: "
            + "; ".join(
                f"{measure} {num(d, _digits(measure))}"
                for (e, measure), d in small.items()
                if e == env
            )
            + ".",
            "",
        ]
    return lines
