"""The report of a sweep directory: runs.csv (one row per run), summary.csv (one per
configuration), report.md with the paper's claims and the label efficiency checked, and figures.

Reading files is separate from the numbers: ``summarise``, ``curves``, ``phase_times`` and
``runs_rows`` are pure functions of run records (``records``), so they are tested without a
sweep. The figures are in ``figures``, the paper's Table 1 and claims in ``paper``, the
label-efficiency figures in ``efficiency``, the one test of every claim in ``stats``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dadagger.errors import UserError
from dadagger.experiments import comparisons, efficiency, records
from dadagger.experiments.curves import curves_csv, shots_csv
from dadagger.experiments.figures import (
    plot_curves,
    plot_label_efficiency,
    plot_missed,
    plot_test_success,
    write_histograms,
)
from dadagger.experiments.paper import (
    CAR_RACING,
    PAPER_INITIAL_SIZE,
    PAPER_ONESHOT_SIZE,
    claim_markdown,
    table1,
    table1_markdown,
)
from dadagger.experiments.records import (  # noqa: F401  (parse_metrics, per_env, read_sweep_dir: the API)
    DAGGER,
    PHASE_NAMES,
    RANDOM,
    Configuration,
    configurations,
    counterpart_key,
    has_start_set,
    parse_metrics,
    per_env,
    read_sweep_dir,
    varying_keys,
)
from dadagger.experiments.stats import TEST_RULE, binomial_pct, se, versus
from dadagger.experiments.text import md_table as _md_table
from dadagger.experiments.text import num as _f
from dadagger.experiments.text import pm as _pm
from dadagger.experiments.text import se_header
from dadagger.storage.atomic import atomic_write_bytes

_LEVEL_COLUMNS = [
    f"labels_to_{lv}pct_expert{kind}{stat}"
    for lv in efficiency.LEVELS
    for kind in ("", "_stays")
    for stat in ("", "_se", "_seeds")
]
SUMMARY_COLUMNS = [
    "configuration",
    "env",
    "method",
    "members",
    "alpha",
    "threshold",
    "seeds",
    "recommended",
    "final_return_mean",
    "final_return_std",
    "final_return_se",
    "success_pct",
    "success_se_pct",
    "success_binomial_pct",
    "lap_success_pct",
    "lap_success_se_pct",
    "queries_mean",
    "loop_queries_mean",
    "pct_of_dagger_return",
    "pct_of_dagger_queries",
    "pct_of_expert_return",
    "test_seeds",
    "test_success_pct",
    "test_success_se_pct",
    "test_success_binomial_pct",
    "test_return_mean",
    "test_return_std",
    "label_horizon",
    *_LEVEL_COLUMNS,
    "auc_norm",
    "auc_norm_se",
    "oneshot_dataset_size",
    "oneshot_success_pct",
    "oneshot_return_mean",
    "oneshot_test_success_pct",
]


# --- numbers (pure) ---------------------------------------------------------------------


def _row(c: Configuration, expert: float | None, horizon: float | None) -> dict:
    cfg, finals = c.config, [r["metrics"][-1] for r in c.runs]
    returns = [f["eval_return_mean"] for f in finals]
    rates = [f["eval_success_rate"] for f in finals]
    row = {
        "configuration": c.label,
        "env": c.env,
        "method": cfg["method"],
        "members": cfg["members"],
        "alpha": cfg["alpha"],
        "threshold": cfg.get("threshold"),
        "seeds": len(c.runs),
        "recommended": cfg["method"] == records.RECOMMENDED,
        "final_return_mean": _mean(returns),
        "final_return_std": _std(returns),
        "final_return_se": se(returns),
        "queries_mean": float(np.mean([f["cumulative_queries"] for f in finals])),
        "loop_queries_mean": float(
            np.mean(
                [
                    f["cumulative_queries"] - r["metrics"][0]["queries"]
                    for f, r in zip(finals, c.runs, strict=True)
                ]
            )
        ),
        "success_pct": None,
        "success_se_pct": None,
        "success_binomial_pct": None,
        "lap_success_pct": None,
        "lap_success_se_pct": None,
        "start_set": has_start_set(cfg),
        "_key": c.key,
        "_dagger": counterpart_key(cfg, DAGGER),
        "_random": counterpart_key(cfg, RANDOM),
        **test_numbers([r["test"] for r in c.runs if r.get("test")]),
        **oneshot_numbers([r["oneshot"] for r in c.runs if r.get("oneshot")]),
        **efficiency.efficiency(c, expert, horizon),
        "pct_of_expert_return": _pct(_mean(returns), expert),
    }
    if rates and all(r is not None for r in rates):
        laps = [100.0 * (r == 1.0) for r in rates]
        episodes = sum(r["config"]["eval_episodes"] for r in c.runs)
        row |= {
            "success_pct": 100 * float(np.mean(rates)),
            "success_se_pct": _scaled(se(rates)),
            "success_binomial_pct": binomial_pct(float(np.mean(rates)), episodes),
            "lap_success_pct": float(np.mean(laps)),
            "lap_success_se_pct": se(laps),
        }
    return row


def summarise(runs: list[dict], expert_return: Any = None, label_horizon: Any = None) -> list[dict]:
    """One row per configuration (``records.configurations``) over its finished seeds.

    Final = the last iteration's evaluation. ``*_se``: standard error of the per-seed values
    (sample std / sqrt(seeds)), the headline error; ``*_std``: population std over seeds;
    ``*_binomial_pct``: sqrt(p(1-p)/n) pooled over all episodes (understates the seed noise).
    lap success: share of seeds whose final policy succeeded on every evaluation episode.
    ``test_*``/``oneshot_*``: over the seeds that have a test.json/oneshot.json. The label
    efficiency columns are ``efficiency.efficiency``'s; ``expert_return`` and ``label_horizon``
    are one number or ``{env: number}`` (``per_env``). ``_key``, ``_dagger``, ``_random``: the
    grouping keys of the row and of its DAgger and random counterparts.
    """
    confs = configurations(runs)
    envs = list(dict.fromkeys(c.env for c in confs))
    experts = per_env(expert_return, envs, "expert_return")
    horizon = efficiency.horizons(confs, per_env(label_horizon, envs, "label_horizon"))
    rows = [_row(c, experts.get(c.env), horizon.get(c.env)) for c in confs]
    by_key = {r["_key"]: r for r in rows}
    for row in rows:
        ref = by_key.get(row["_dagger"])
        if ref is None:
            row["pct_of_dagger_return"] = row["pct_of_dagger_queries"] = None
            continue
        row["pct_of_dagger_return"] = _pct(row["final_return_mean"], ref["final_return_mean"])
        row["pct_of_dagger_queries"] = _pct(row["queries_mean"], ref["queries_mean"])
    return rows


def test_numbers(tests: list[dict], prefix: str = "") -> dict:
    """Over seeds' test records (test.json, or a oneshot.json's ``test_*`` keys with
    ``prefix="test_"``): ``test_seeds``, ``test_success_pct`` ± ``test_success_se_pct`` (the
    per-seed rates' standard error) and ``test_success_binomial_pct`` (pooled over all their
    test episodes), ``test_return_mean`` ± ``test_return_se`` (``_std``: population std)."""
    returns = [t[f"{prefix}return_mean"] for t in tests]
    out = {
        "test_seeds": len(tests),
        "test_return_mean": _mean(returns),
        "test_return_std": _std(returns),
        "test_return_se": se(returns),
        "test_success_pct": None,
        "test_success_se_pct": None,
        "test_success_binomial_pct": None,
    }
    rates = [t.get(f"{prefix}success_rate") for t in tests]
    have = [r for r in rates if r is not None]
    if tests and len(have) == len(rates):
        p = float(np.mean(have))
        episodes = sum(len(t[f"{prefix}returns"]) for t in tests)
        out |= {
            "test_success_pct": 100 * p,
            "test_success_se_pct": _scaled(se(have)),
            "test_success_binomial_pct": binomial_pct(p, episodes),
        }
    return out


def oneshot_numbers(shots: list[dict]) -> dict:
    """Over seeds' oneshot.json: mean dataset size, return mean, s.e. and std of the per-seed
    means, and success % = share of seeds whose fresh policy succeeded on every evaluation
    episode ± its standard error over seeds."""
    returns = [s["eval_return_mean"] for s in shots]
    out = {
        "oneshot_seeds": len(shots),
        "oneshot_return_mean": _mean(returns),
        "oneshot_return_std": _std(returns),
        "oneshot_return_se": se(returns),
        "oneshot_success_pct": None,
        "oneshot_success_se_pct": None,
        "oneshot_dataset_size": _mean([s["dataset_size"] for s in shots]),
    }
    rates = [s.get("eval_success_rate") for s in shots]
    if shots and all(r is not None for r in rates):
        laps = [100.0 * (r == 1.0) for r in rates]
        out |= {"oneshot_success_pct": float(np.mean(laps)), "oneshot_success_se_pct": se(laps)}
    tested = test_numbers([s for s in shots if "test_returns" in s], prefix="test_")
    out |= {
        "oneshot_test_success_pct": tested["test_success_pct"],
        "oneshot_test_success_se_pct": tested["test_success_se_pct"],
    }
    return out


def curves(runs: list[dict]) -> list[dict]:
    """Per configuration, per iteration reached by all its finished seeds: mean, standard error
    (``_se``, the figures' band) and population std over seeds of the eval return and success
    rate (%), and the mean cumulative expert queries."""
    out = []
    for c in configurations(runs):
        n = min(len(r["metrics"]) for r in c.runs)
        keys = ("eval_return_mean", "eval_success_rate", "cumulative_queries")
        ret, succ, queries = (
            np.array([[_nan(row[k]) for row in r["metrics"][:n]] for r in c.runs]) for k in keys
        )
        succ = 100 * succ
        out.append(
            {
                "configuration": c.label,
                "key": c.key,
                "env": c.env,
                "method": c.config["method"],
                "reference": c.reference,
                "seeds": len(c.runs),
                "iteration": [r["iteration"] for r in c.runs[0]["metrics"][:n]],
                "queries": queries.mean(axis=0).tolist(),
                "return_mean": ret.mean(axis=0).tolist(),
                "return_std": ret.std(axis=0).tolist(),
                "return_se": _se_columns(ret),
                "success_mean": succ.mean(axis=0).tolist(),
                "success_std": succ.std(axis=0).tolist(),
                "success_se": _se_columns(succ),
            }
        )
    return out


def _se_columns(values: np.ndarray) -> list[float]:
    """Per column (iteration), the standard error over the rows (seeds); 0 with one seed."""
    if len(values) < 2:
        return [0.0] * values.shape[1]
    return (values.std(axis=0, ddof=1) / math.sqrt(len(values))).tolist()


def _seconds(run: dict) -> dict:
    out = {p: sum(row.get(f"{p}_seconds") or 0.0 for row in run["metrics"]) for p in PHASE_NAMES}
    for extra in ("test", "oneshot"):
        out[extra] = (run.get(extra) or {}).get("seconds") or 0.0
    out["oneshot"] += sum(s.get("seconds") or 0.0 for s in run.get("shots") or [])
    return out | {"total": sum(out.values())}


def phase_times(runs: list[dict]) -> dict:
    """Mean per-run seconds of each loop phase (summed over iterations; the one-shot refit
    where there is one) per configuration of finished runs, and the sweep's total hours over
    every run with metrics, unfinished ones included."""
    rows = []
    for c in configurations(runs):
        per_run = [_seconds(r) for r in c.runs]
        rows.append(
            {
                "configuration": c.label,
                "runs": len(c.runs),
                **{k: float(np.mean([s[k] for s in per_run])) for k in per_run[0]},
            }
        )
    counted = [_seconds(r) for r in runs if r["metrics"]]
    return {
        "rows": rows,
        "runs_counted": len(counted),
        "shots": any(r.get("shots") for r in runs),
        "sweep_hours": sum(s["total"] for s in counted) / 3600,
    }


def _nan(x: float | None) -> float:
    return float("nan") if x is None else float(x)


def _mean(xs: list) -> float | None:
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def _std(xs: list) -> float | None:
    xs = [x for x in xs if x is not None]
    return float(np.std(xs)) if xs else None


def _scaled(x: float | None) -> float | None:
    return None if x is None else 100.0 * x


def _pct(x: float | None, ref: float | None) -> float | None:
    return None if x is None or not ref else 100.0 * x / ref


# --- runs.csv (pure) --------------------------------------------------------------------


def runs_rows(
    runs: list[dict],
    experts: dict[str, float] | None = None,
    horizon: dict[str, float] | None = None,
) -> list[dict]:
    """runs.csv: one row per run with a config: the config keys that vary in the sweep, its
    status, start set (iteration 0), final and test figures, queries, dataset size, episode
    lengths, label efficiency and the seconds of each phase."""
    experts, horizon = experts or {}, horizon or {}
    keys, out = varying_keys(runs), []
    for run in (r for r in runs if r["config"]):
        cfg, m = run["config"], run["metrics"]
        first, last = (m[0], m[-1]) if m else ({}, {})
        loop = [row["visited_states"] for row in m[1:] if row.get("visited_states") is not None]
        test, shot = run.get("test") or {}, run.get("oneshot") or {}
        row = {
            "name": run["name"],
            "status": run["status"],
            "env": cfg["env"],
            "method": cfg["method"],
            "seed": cfg["seed"],
            **{k: cfg.get(k) for k in keys},
            "iterations_done": last.get("iteration"),
            "start_labels": first.get("queries"),
            "start_return": first.get("eval_return_mean"),
            "start_success_rate": first.get("eval_success_rate"),
            "queries": last.get("cumulative_queries"),
            "loop_queries": last["cumulative_queries"] - first["queries"] if m else None,
            "dataset_size": last.get("dataset_size"),
            "final_return": last.get("eval_return_mean"),
            "final_success_rate": last.get("eval_success_rate"),
            "final_episode_length": last.get("eval_episode_length"),
            "rollout_states_mean": _mean(loop),
            "rollout_states_min": min(loop, default=None),
            "rollout_states_max": max(loop, default=None),
            "test_episodes": len(test.get("returns", [])) or None,
            "test_return": test.get("return_mean"),
            "test_success_rate": test.get("success_rate"),
            "oneshot_dataset_size": shot.get("dataset_size"),
            "oneshot_return": shot.get("eval_return_mean"),
            "oneshot_success_rate": shot.get("eval_success_rate"),
            "oneshot_test_success_rate": shot.get("test_success_rate"),
        }
        expert = efficiency.usable_expert(experts.get(cfg["env"]))
        row |= efficiency.run_efficiency(run, expert, horizon.get(cfg["env"])) if m else {}
        row |= {f"{k}_seconds": v for k, v in _seconds(run).items()} if m else {}
        out.append(row)
    return out


# --- rendering --------------------------------------------------------------------------


def csv_text(rows: list[dict], columns: list[str], cell: Callable[[Any], str] | None = None) -> str:
    """``rows`` as CSV text with ``columns`` (others ignored), each value through ``cell``
    (default: JSON for lists and mappings, lower-case booleans, floats to 6 significant
    digits, empty for None)."""
    cell = cell or _csv_value
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: cell(row.get(k)) for k in columns})
    return buf.getvalue()


def summary_csv(summary: list[dict]) -> str:
    return csv_text(summary, SUMMARY_COLUMNS)


def runs_csv(rows: list[dict]) -> str:
    return csv_text(rows, list(dict.fromkeys(k for row in rows for k in row)))


def _csv_value(x) -> str:
    if isinstance(x, (list, dict)):
        return json.dumps(x, sort_keys=True)
    return (
        ""
        if x is None
        else str(x).lower()
        if isinstance(x, bool)
        else f"{x:.6g}"
        if isinstance(x, float)
        else str(x)
    )


def summary_markdown(summary: list[dict], expert_known: bool) -> list[str]:
    success = any(r["success_pct"] is not None for r in summary)
    tested = any(r["test_seeds"] for r in summary)
    seeds = [r["seeds"] for r in summary]
    header = [
        "configuration",
        "seeds",
        se_header("final return", seeds),
        "% of DAgger's return",
    ]
    header += ["% of expert's return"] * expert_known + ["total queries", "% of DAgger's queries"]
    header += [se_header("success %", seeds), se_header("lap success %", seeds)] * success
    header += [
        se_header("test success %", [r["test_seeds"] for r in summary]),
        "test: ± pooled binomial",
    ] * tested
    body = []
    for r in summary:
        line = [
            r["configuration"] + " *(recommended)*" * r["recommended"],
            str(r["seeds"]),
            _pm(r["final_return_mean"], r["final_return_se"], 1),
            _f(r["pct_of_dagger_return"]),
        ]
        line += [_f(r["pct_of_expert_return"])] * expert_known
        line += [_f(r["queries_mean"], 0), _f(r["pct_of_dagger_queries"])]
        if success:
            line += [
                _pm(r["success_pct"], r["success_se_pct"], 0),
                _pm(r["lap_success_pct"], r["lap_success_se_pct"], 0),
            ]
        if tested:
            line += [
                _pm(r["test_success_pct"], r["test_success_se_pct"], 0),
                _f(r["test_success_binomial_pct"], 0),
            ]
        body.append(line)
    return _md_table(header, body)


DEFINITIONS = f"""\
- *seeds* are the independent samples: every ± in this report, of a return, a success rate, a
  lap share, an AUC or a label count, and every band of its figures, is the standard error of
  the mean over seeds, s.e. = sample std / sqrt(seeds) (summary.csv's `*_std` columns hold the
  population std over seeds beside it); {TEST_RULE}.
- *final*: the evaluation after the last iteration (the run's `eval_episodes` fixed-seed
  episodes); returns are per-episode means, then over seeds.
- *success %*: mean over seeds of the final success rate (the binomial error pooled over all
  final evaluation episodes is `success_binomial_pct` in summary.csv).
- *lap success %*: share of seeds whose final policy succeeded on ALL its evaluation episodes
  (the paper's Table 1: % of seeds whose final policy completes the lap).
- *queries*: expert labels bought in total (`cumulative_queries` of the last iteration,
  the start set included; `loop_queries_mean` in summary.csv and "in the loop" in Table 1
  leave the start set out); *% of DAgger's* compares means with the DAgger configuration that
  differs only in the query rule (a ratio of means: with negative returns, below 100 is better).
- runs.csv has every run's own figures and curves.csv its per-iteration ones, from which each
  number and figure here can be recomputed; label_histograms.csv, where there are steering
  histograms, holds their bin counts (they read the datasets).
"""


TEST_DEFINITION = """\
- *test success %*: the final policy on `test_episodes` further episodes (seeds below
  `eval_seed`, never rolled out or evaluated during the run; test.json): mean over seeds of the
  success rate ± its standard error over seeds; *± pooled binomial*: sqrt(p(1-p)/n) over all
  those episodes, which treats tracks of one policy as independent and so understates the noise.
"""


def oneshot_markdown(summary: list[dict], runs: list[dict]) -> list[str]:
    rows = [r for r in summary if r["oneshot_seeds"]]
    waiting = [
        r["name"]
        for r in runs
        if r["status"] == "finished" and r["config"].get("oneshot") and not r.get("oneshot")
    ]
    if not rows and not waiting:
        return []
    lines = [
        "## One-shot: a fresh policy trained once on the final dataset",
        "",
        f"Paper (empty start): final dataset {PAPER_ONESHOT_SIZE} samples (the authors' "
        f"initial set: {PAPER_INITIAL_SIZE:,}); the fresh policy completes the lap. "
        "*success %*: share of seeds whose fresh policy succeeded on ALL its evaluation "
        "episodes; both ± the standard error over seeds.",
        "",
    ]
    tested = any(r["oneshot_test_success_pct"] is not None for r in rows)
    seeds = [r["oneshot_seeds"] for r in rows]
    lines += _md_table(
        [
            "configuration",
            "seeds",
            "final dataset size",
            se_header("one-shot success %", seeds),
            se_header("one-shot return", seeds),
            *[se_header("one-shot test success %", seeds)] * tested,
        ],
        [
            [
                r["configuration"],
                str(r["oneshot_seeds"]),
                _f(r["oneshot_dataset_size"], 0),
                _pm(r["oneshot_success_pct"], r["oneshot_success_se_pct"], 0),
                _pm(r["oneshot_return_mean"], r["oneshot_return_se"], 1),
                *[_pm(r["oneshot_test_success_pct"], r["oneshot_test_success_se_pct"], 0)] * tested,
            ]
            for r in rows
        ],
    )
    if waiting:
        lines += ["", "Finished but without oneshot.json yet: " + ", ".join(waiting) + "."]
    return [*lines, ""]


def _dur(seconds: float) -> str:
    return (
        f"{seconds:.1f} s"
        if seconds < 120
        else f"{seconds / 60:.1f} min"
        if seconds < 7200
        else f"{seconds / 3600:.2f} h"
    )


def timing_markdown(times: dict) -> list[str]:
    phases = [*PHASE_NAMES, *[x for x in ("test", "oneshot") if any(r[x] for r in times["rows"])]]
    lines = [
        "## Phase timings",
        "",
        "Mean wall time per run of each phase of the loop, summed over its iterations "
        "(`*_seconds` in metrics.csv and runs.csv; test: the final policy's test episodes; "
        "oneshot: the one-shot refit and its evaluation"
        + (", and those at fixed label counts" if times["shots"] else "")
        + "), over finished runs; start-up and checkpoint writing are not timed.",
        "",
    ]
    lines += _md_table(
        ["configuration", "runs", *phases, "total"],
        [
            [r["configuration"], str(r["runs"]), *[_dur(r[p]) for p in [*phases, "total"]]]
            for r in times["rows"]
        ],
    )
    return [
        *lines,
        "",
        f"Total compute of the sweep: {times['sweep_hours']:.3g} h (the sum of "
        f"these phases over all {times['runs_counted']} runs with metrics, "
        "unfinished included).",
        "",
    ]


def _header(meta: dict, runs: list[dict], sweep_dir: Path, experts: dict[str, float]) -> list[str]:
    command = meta.get("command", "") or f"dadagger sweep <preset-or-file> --out {sweep_dir}"
    source = command.removeprefix("dadagger sweep ").split(" --out")[0]
    finished = [r for r in runs if r["status"] == "finished"]
    lines = [f"# Sweep report: {source}", ""]
    if meta.get("description"):
        lines += [meta["description"], ""]
    given = (
        "; ".join(f"{env} {v:g}" for env, v in experts.items())
        if len(experts) > 1
        else "".join(f"{v:g}" for v in experts.values())
    )
    lines += [
        f"Produced by `{command.split(' --out')[0]} --out {sweep_dir}` then "
        f"`dadagger report {sweep_dir}`" + (f" (expert return {given})" if experts else "") + ".",
        "",
        f"Runs: {len(finished)} of {len(runs)} finished; tables and plots use finished runs "
        "only; runs.csv lists every run.",
        "",
    ]
    missing = [r for r in runs if r["status"] != "finished"]
    if missing:
        lines += ["Missing or unfinished runs:", ""]
        lines += [
            f"- {r['name']}: {r['status']}" + (f" ({r['detail']})" if r["detail"] else "")
            for r in missing
        ]
        lines.append("")
    return lines


def render_markdown(
    meta: dict,
    runs: list[dict],
    summary: list[dict],
    sweep_dir: Path,
    experts: dict[str, float],
    plots: list[str],
    histograms: Sequence[str] = (),
    horizon: dict[str, float] | None = None,
    efficiency_plot: str | None = None,
    paired: list[comparisons.Comparison] | None = None,
) -> str:
    """report.md; ``histograms`` is the label-histogram section (figures.write_histograms);
    ``paired``: the comparisons of the paired test, where the report uses it."""
    finished = [r for r in runs if r["status"] == "finished"]
    lines = _header(meta, runs, sweep_dir, experts)
    lines += [
        "## Definitions",
        "",
        DEFINITIONS + TEST_DEFINITION * any(r["test_seeds"] for r in summary),
    ]
    envs = {r["config"]["env"] for r in finished}
    started = [r for r in summary if r["start_set"]]  # Table 1 had an initial set
    table = table1(started) if envs == {CAR_RACING} and started else None
    if envs == {CAR_RACING} and started and not table:
        lines += [
            "(The paper's Table 1 is left out: the sweep varies keys other than the query "
            "rule, M and alpha; see the summary.)",
            "",
        ]
    if table:
        lines += [
            "## Car Racing: lap success % (the paper's Table 1)",
            "",
            "Ours: lap success % ± its standard error over seeds (n seeds); the paper's "
            "numbers beside ours; mean total expert queries per run; test: success on the "
            "unseen test tracks ± its standard error over seeds.",
            "",
        ]
        lines += [*table1_markdown(table), ""]
    lines += ["## Summary (also in summary.csv)", ""]
    lines += summary_markdown(summary, bool(experts)) if summary else ["No finished runs yet."]
    lines.append("")
    for name in plots:
        lines += [f"![{name}]({name})", ""]
    lines += claim_markdown(summary, envs, table, experts)
    auc = (
        None
        if paired is None
        else {f.conf.key: f.result.verdict() for f in paired if f.measure == "AUC"}
    )
    lines += efficiency.markdown(
        configurations(runs),
        {r["_key"]: r for r in summary},
        experts,
        horizon or {},
        efficiency_plot,
        auc,
    )
    lines += comparisons.markdown(paired or [])
    lines += oneshot_markdown(summary, runs) + list(histograms)
    if finished:
        lines += timing_markdown(phase_times(runs))
    return "\n".join(lines)


def write_report(
    sweep_dir: str | Path, *, expert_return: Any = None, against: str | Path | None = None
) -> list[Path]:
    """Write report.md, summary.csv, runs.csv, curves.csv (``curves``: per run and iteration;
    shots.csv where runs made one-shot refits at fixed label counts; comparisons.csv where
    sweep.yaml's ``report.test`` is ``paired``), return.png (and success.png where success is
    defined, test_success.png where runs have test episodes, label_efficiency.png where the
    expert's return is known, label_histograms.png where the action is 1-D steering).
    ``expert_return`` overrides sweep.yaml's ``report.expert_return``; ``against``, an earlier
    sweep's summary.csv, adds a section comparing each configuration with its figures there."""
    root = Path(sweep_dir)
    meta, runs = read_sweep_dir(root)
    settings = meta.get("report") or {}
    confs = configurations(runs)
    envs = list(dict.fromkeys(c.env for c in confs))
    experts = per_env(
        settings.get("expert_return") if expert_return is None else expert_return,
        envs,
        "expert_return",
    )
    horizon = efficiency.horizons(
        confs, per_env(settings.get("label_horizon"), envs, "label_horizon")
    )
    summary = summarise(runs, experts, horizon)
    written, plots = [root / "summary.csv", root / "runs.csv", root / "curves.csv"], []
    if any(r.get("shots") for r in runs):
        written.append(root / "shots.csv")
        atomic_write_bytes(written[-1], shots_csv(runs).encode())
    paired = None
    if _test(settings) == "paired":
        paired = comparisons.compare(confs, experts, horizon)
        written.append(root / "comparisons.csv")
        atomic_write_bytes(
            written[-1], csv_text(comparisons.rows(paired), comparisons.COLUMNS).encode()
        )
    atomic_write_bytes(written[0], summary_csv(summary).encode())
    atomic_write_bytes(written[1], runs_csv(runs_rows(runs, experts, horizon)).encode())
    atomic_write_bytes(written[2], curves_csv(runs).encode())
    curve_list = curves(runs)
    if curve_list:
        success = any(not np.isnan(c["success_mean"]).all() for c in curve_list)
        for metric in ["return", "success"] if success else ["return"]:
            plot_curves(curve_list, root / f"{metric}.png", metric, experts)
            plots.append(f"{metric}.png")
    if plot_test_success(summary, root / "test_success.png"):
        plots.append("test_success.png")
    if plot_missed(confs, root / "missed.png"):
        plots.append("missed.png")
    drawn = plot_label_efficiency(confs, root / "label_efficiency.png", experts, horizon)
    figure = "label_efficiency.png" if drawn else None
    histograms = write_histograms(runs, root / "label_histograms.png")
    extra = [root / figure] if figure else []
    if any("label_histograms.png" in line for line in histograms):
        extra += [root / "label_histograms.png", root / "label_histograms.csv"]
    markdown = render_markdown(
        meta, runs, summary, root, experts, plots, histograms, horizon, figure, paired
    )
    if against is not None:
        markdown += "\n" + "\n".join(against_markdown(summary, read_summary(against), against))
    atomic_write_bytes(root / "report.md", markdown.encode())
    return [root / "report.md", *written, *(root / p for p in plots), *extra]


def _test(settings: dict) -> str:
    """sweep.yaml's ``report.test``: ``noise`` (the default: twice the combined standard error,
    unpaired) or ``paired`` (``comparisons``: paired by seed, Holm-corrected)."""
    test = settings.get("test", "noise")
    if test not in ("noise", "paired"):
        raise UserError(f"report.test: noise or paired, got {test!r}")
    return test


# --- against an earlier sweep -------------------------------------------------------------


def read_summary(path: str | Path) -> list[dict]:
    """An earlier sweep's summary.csv: numbers as floats, empty cells as None."""
    try:
        with Path(path).open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise UserError(f"--against {path}: cannot read it ({exc.strerror})") from None
    if not rows or "configuration" not in rows[0]:
        raise UserError(f"--against {path}: not a summary.csv (no configuration column)")
    return [{k: _cell(v) for k, v in r.items()} for r in rows]


def _cell(text: str | None) -> Any:
    if text in (None, ""):
        return None
    try:
        return float(text)
    except ValueError:
        return text


def _return_se(row: dict) -> float | None:
    """The final return's standard error over seeds; older summaries hold only the population
    std, from which it follows: std * sqrt(n / (n - 1)) / sqrt(n)."""
    if row.get("final_return_se") is not None:
        return row["final_return_se"]
    n, std = row.get("seeds"), row.get("final_return_std")
    return None if n is None or std is None or n < 2 else std / math.sqrt(n - 1)


AGAINST = [  # (what, its column, its standard error)
    ("final return", "final_return_mean", _return_se),
    ("test success %", "test_success_pct", lambda r: r.get("test_success_se_pct")),
]


def against_markdown(summary: list[dict], before: list[dict], source: str | Path) -> list[str]:
    """Each configuration against the same one in ``before``: the final return and the test
    success with the report's test (seed-level errors), and the labels bought in the loop."""
    old = {r["configuration"]: r for r in before}
    pairs = [(r, old[r["configuration"]]) for r in summary if r["configuration"] in old]
    lines = [
        f"## Against an earlier sweep: `{source}`",
        "",
        "Each configuration now against the same configuration there: mean ± standard error "
        f"over seeds, and the verdict of the report's test ({TEST_RULE}); labels: mean "
        "labels bought in the loop.",
        "",
    ]
    if not pairs:
        return [*lines, "No configuration of this sweep is in it.", ""]
    shown = [m for m in AGAINST if any(r.get(m[1]) is not None for r, _ in pairs)]
    header = ["configuration"]
    for what, _, _ in shown:
        header += [f"{what}: before (mean ± s.e.)", "now (mean ± s.e.)", "verdict"]
    rows, verdicts = [], {m[0]: list[str]() for m in shown}
    for now, then in pairs:
        cells = [now["configuration"]]
        for what, column, err in shown:
            a, b, se_a, se_b = now.get(column), then.get(column), err(now), err(then)
            verdict = versus(a, se_a, b, se_b).removesuffix(" of").removesuffix(" with")
            verdicts[what].append(verdict)
            cells += [_pm(b, se_b, 1), _pm(a, se_a, 1), verdict]
        labels = [_f(then.get("loop_queries_mean"), 0), _f(now["loop_queries_mean"], 0)]
        rows.append([*cells, *labels])
    lines += _md_table([*header, "labels: before", "now"], rows)
    lines.append("")
    for what, said in verdicts.items():
        counts = ", ".join(f"{said.count(v)} {v}" for v in dict.fromkeys(said))
        lines.append(f"- {what}, now against before: {counts} (of {len(said)} configurations).")
    return [*lines, ""]
