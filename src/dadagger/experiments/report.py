"""The report of a sweep directory: summary.csv, report.md with the paper's claims checked, and
plots of return and success against iterations and against cumulative expert queries.

Reading files is separate from the numbers: ``summarise``, ``curves`` and ``phase_times`` are
pure functions of run records (plain dicts), so they are tested without a sweep. The figures
are in ``figures``; the paper's Table 1 and the ``*_claim`` checks are in ``paper``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import yaml

from dadagger.config import RunConfig
from dadagger.errors import UserError
from dadagger.experiments.figures import plot_curves, plot_test_success, write_histograms
from dadagger.experiments.paper import (
    CAR_RACING,
    PAPER_INITIAL_SIZE,
    PAPER_ONESHOT_SIZE,
    _f,
    _md_table,
    _pm,
    claim_markdown,
    table1,
    table1_markdown,
)

SUMMARY_COLUMNS = [
    "configuration", "method", "members", "alpha", "seeds", "final_return_mean", "final_return_std",
    "success_pct", "success_std_pct", "lap_success_pct", "lap_success_std_pct", "queries_mean", "loop_queries_mean",
    "pct_of_dagger_return", "pct_of_dagger_queries", "pct_of_expert_return",
    "test_success_pct", "test_success_std_pct", "test_success_se_pct", "test_return_mean", "test_return_std",
    "oneshot_dataset_size", "oneshot_success_pct", "oneshot_return_mean", "oneshot_test_success_pct",
]
PHASE_NAMES = ("rollout", "score", "query", "fit", "eval")
_INT_METRICS = {"iteration", "visited_states", "queries", "cumulative_queries", "dataset_size"}


# --- reading ----------------------------------------------------------------------------

def read_sweep_dir(sweep_dir: str | Path) -> tuple[dict, list[dict]]:
    """``(sweep.yaml as a dict or {}, runs)``; a run record is ``{name, path, config, metrics,
    test, oneshot, status, detail}`` with ``status`` one of finished, partial, not started,
    unreadable, and ``test``/``oneshot`` the run's test.json/oneshot.json or None."""
    root = Path(sweep_dir)
    if not root.is_dir():
        raise UserError(f"report: {root} is not a directory")
    sweep_file = root / "sweep.yaml"
    meta = (yaml.safe_load(sweep_file.read_text()) or {}) if sweep_file.exists() else {}
    runs_dir = root / "runs" if (root / "runs").is_dir() else root
    expected = dict(meta.get("runs") or {})
    found = sorted(p.parent.name for p in runs_dir.glob("*/config.json"))
    names = list(expected) + [n for n in found if n not in expected]
    if not names:
        raise UserError(f"report: {root} holds no sweep.yaml and no run directories")
    return meta, [_read_run(runs_dir / name, name, expected.get(name)) for name in names]


def _read_run(path: Path, name: str, config: dict | None) -> dict:
    record = {"name": name, "path": str(path), "config": config, "metrics": [], "test": None,
              "oneshot": None, "status": "not started", "detail": ""}
    try:
        if (path / "config.json").exists():
            record["config"] = json.loads((path / "config.json").read_text())
        if (path / "metrics.csv").exists():
            record["metrics"] = parse_metrics((path / "metrics.csv").read_text())
        for extra in ("test", "oneshot"):
            if (path / f"{extra}.json").exists():
                record[extra] = json.loads((path / f"{extra}.json").read_text())
    except (OSError, ValueError) as exc:
        return {**record, "status": "unreadable", "detail": str(exc)}
    if record["config"] is None:
        return {**record, "status": "unreadable", "detail": "no config.json"}
    try:  # keys added to RunConfig since the run started take their defaults, as on resume
        record["config"] = RunConfig.from_dict(record["config"]).to_dict()
    except (UserError, TypeError):
        pass  # from a newer version: group it as it is
    return {**record, **run_status(record["config"], record["metrics"])}


def parse_metrics(text: str) -> list[dict]:
    """metrics.csv text -> rows of ints/floats (None where empty)."""
    rows = []
    for row in csv.DictReader(io.StringIO(text)):
        rows.append({k: None if v in ("", None) else (int(v) if k in _INT_METRICS else float(v))
                     for k, v in row.items()})
    return rows


def run_status(config: dict, metrics: list[dict]) -> dict:
    """``{status, detail}``: finished when metrics reach iteration ``config['iterations']``."""
    total = config["iterations"] + 1
    if metrics and metrics[-1]["iteration"] == config["iterations"] and len(metrics) == total:
        return {"status": "finished", "detail": ""}
    if metrics:
        return {"status": "partial", "detail": f"{len(metrics)} of {total} iterations"}
    return {"status": "not started", "detail": ""}


# --- numbers (pure) ---------------------------------------------------------------------

def configuration_label(name: str) -> str:
    """A run name without its seed token: ``dadagger-M10-a0.1-s3`` -> ``dadagger-M10-a0.1``."""
    return re.sub(r"-s\d+$", "", name)


def _group_key(config: dict) -> str:
    return json.dumps({k: v for k, v in config.items() if k != "seed"}, sort_keys=True)


def _dagger_key(config: dict) -> str:
    """What a configuration shares with its DAgger reference: all but the query rule."""
    drop = {"seed", "method", "alpha", "threshold"}
    if config.get("uncertainty") == "dropout":
        drop.add("members")
    return json.dumps({k: v for k, v in config.items() if k not in drop}, sort_keys=True)


def _groups(runs: list[dict]) -> list[list[dict]]:
    groups: dict[str, list[dict]] = {}
    for run in runs:
        if run["status"] == "finished":
            groups.setdefault(_group_key(run["config"]), []).append(run)
    return list(groups.values())


def binomial_std_pct(p: float, n: int) -> float:
    """Standard error of a success share ``p`` measured on ``n`` trials, in %."""
    return 100.0 * math.sqrt(p * (1.0 - p) / n) if n else float("nan")


def summarise(runs: list[dict], expert_return: float | None = None) -> list[dict]:
    """One row per configuration (the config without its seed) over its finished seeds.

    Final = the last iteration's evaluation. success: mean final success rate, binomial std over
    all final evaluation episodes; lap success: share of seeds whose final policy succeeded on
    every evaluation episode, binomial std over seeds. Stds over seeds are population stds.
    ``test_*``: over the seeds that have a test.json, the mean test success rate with the
    binomial std over all their test episodes, and the return over seeds.
    ``oneshot_*``: the same over the seeds that have a oneshot.json (see ``oneshot_numbers``).
    """
    rows = []
    for group in _groups(runs):
        cfg, finals = group[0]["config"], [r["metrics"][-1] for r in group]
        returns = [f["eval_return_mean"] for f in finals]
        rates = [f["eval_success_rate"] for f in finals]
        row = {"configuration": configuration_label(group[0]["name"]), "method": cfg["method"],
               "members": cfg["members"], "alpha": cfg["alpha"], "seeds": len(group),
               "final_return_mean": _mean(returns), "final_return_std": _std(returns),
               "queries_mean": float(np.mean([f["cumulative_queries"] for f in finals])),
               "loop_queries_mean": float(np.mean([f["cumulative_queries"] - r["metrics"][0]["queries"]
                                                   for f, r in zip(finals, group)])),
               "success_pct": None, "success_std_pct": None, "lap_success_pct": None,
               "lap_success_std_pct": None, "env": cfg["env"],
               "initial_episodes": cfg["initial_episodes"], "_dagger_key": _dagger_key(cfg),
               **test_numbers([r["test"] for r in group if r.get("test")]),
               **oneshot_numbers([r["oneshot"] for r in group if r.get("oneshot")])}
        if rates and all(r is not None for r in rates):
            p, q = float(np.mean(rates)), float(np.mean([r == 1.0 for r in rates]))
            episodes = sum(r["config"]["eval_episodes"] for r in group)
            row |= {"success_pct": 100 * p, "success_std_pct": binomial_std_pct(p, episodes),
                    "lap_success_pct": 100 * q,
                    "lap_success_std_pct": binomial_std_pct(q, len(group))}
        rows.append(row)
    daggers = {r["_dagger_key"]: r for r in rows if r["method"] == "dagger"}
    for row in rows:  # _dagger_key stays: the claim section pairs rows by it
        ref = daggers.get(row["_dagger_key"])
        row["pct_of_dagger_return"] = _pct(row["final_return_mean"],
                                           ref and ref["final_return_mean"])
        row["pct_of_dagger_queries"] = _pct(row["queries_mean"], ref and ref["queries_mean"])
        row["pct_of_expert_return"] = _pct(row["final_return_mean"], expert_return)
    return sorted(rows, key=_order)


def test_numbers(tests: list[dict], prefix: str = "") -> dict:
    """Over seeds' test records (test.json, or a oneshot.json's ``test_*`` keys with
    ``prefix="test_"``): ``test_seeds``, ``test_success_pct`` ± binomial std over all their test
    episodes, ``test_success_se_pct`` the standard error of the per-seed rates (their sample std
    over sqrt(seeds): the seed-level noise, which the pooled binomial std understates),
    ``test_return_mean`` ± std of the per-seed means."""
    returns = [t[f"{prefix}return_mean"] for t in tests]
    out = {"test_seeds": len(tests), "test_return_mean": _mean(returns), "test_return_std": _std(returns),
           "test_success_pct": None, "test_success_std_pct": None, "test_success_se_pct": None}
    rates = [t.get(f"{prefix}success_rate") for t in tests]
    if tests and all(r is not None for r in rates):
        p = float(np.mean(rates))
        out |= {"test_success_pct": 100 * p,
                "test_success_std_pct": binomial_std_pct(p, sum(len(t[f"{prefix}returns"]) for t in tests)),
                "test_success_se_pct": 100 * float(np.std(rates, ddof=1)) / math.sqrt(len(rates))
                if len(rates) > 1 else None}
    return out


def oneshot_numbers(shots: list[dict]) -> dict:
    """Over seeds' oneshot.json: mean dataset size, return mean/std of the per-seed means, and
    success % = share of seeds whose fresh policy succeeded on every evaluation episode, with
    the binomial std over seeds."""
    returns = [s["eval_return_mean"] for s in shots]
    out = {"oneshot_seeds": len(shots), "oneshot_return_mean": _mean(returns),
           "oneshot_return_std": _std(returns), "oneshot_success_pct": None,
           "oneshot_success_std_pct": None,
           "oneshot_dataset_size": _mean([s["dataset_size"] for s in shots])}
    rates = [s.get("eval_success_rate") for s in shots]
    if shots and all(r is not None for r in rates):
        q = float(np.mean([r == 1.0 for r in rates]))
        out |= {"oneshot_success_pct": 100 * q,
                "oneshot_success_std_pct": binomial_std_pct(q, len(shots))}
    tested = test_numbers([s for s in shots if "test_returns" in s], prefix="test_")
    out |= {"oneshot_test_success_pct": tested["test_success_pct"],
            "oneshot_test_success_std_pct": tested["test_success_std_pct"]}
    return out


def _order(row: dict) -> tuple:
    rank = {"dadagger": 0, "threshold": 1, "random": 2, "dagger": 3}.get(row["method"], 4)
    return rank, row["members"], row["alpha"], row["configuration"]


def curves(runs: list[dict]) -> list[dict]:
    """Per configuration, per iteration reached by all its finished seeds: mean and std over
    seeds of the eval return and success rate (%), and the mean cumulative expert queries."""
    out = []
    for group in _groups(runs):
        n = min(len(r["metrics"]) for r in group)
        keys = ("eval_return_mean", "eval_success_rate", "cumulative_queries")
        ret, succ, queries = (np.array([[_nan(row[k]) for row in r["metrics"][:n]] for r in group])
                              for k in keys)
        succ = 100 * succ
        out.append({"configuration": configuration_label(group[0]["name"]),
                    "method": group[0]["config"]["method"], "seeds": len(group),
                    "members": group[0]["config"]["members"], "alpha": group[0]["config"]["alpha"],
                    "iteration": [r["iteration"] for r in group[0]["metrics"][:n]],
                    "queries": queries.mean(axis=0).tolist(),
                    "return_mean": ret.mean(axis=0).tolist(),
                    "return_std": ret.std(axis=0).tolist(),
                    "success_mean": succ.mean(axis=0).tolist(),
                    "success_std": succ.std(axis=0).tolist()})
    return sorted(out, key=_order)


def phase_times(runs: list[dict]) -> dict:
    """Mean per-run seconds of each loop phase (summed over iterations; the one-shot refit
    where there is one) per configuration of finished runs, and the sweep's total hours over
    every run with metrics, unfinished ones included."""
    def seconds(run: dict) -> dict:
        out = {p: sum(row.get(f"{p}_seconds") or 0.0 for row in run["metrics"])
               for p in PHASE_NAMES}
        for extra in ("test", "oneshot"):
            out[extra] = (run.get(extra) or {}).get("seconds") or 0.0
        return out | {"total": sum(out.values())}

    rows = []
    for group in _groups(runs):
        per_run = [seconds(r) for r in group]
        rows.append({"configuration": configuration_label(group[0]["name"]), "runs": len(group),
                     "method": group[0]["config"]["method"],
                     "members": group[0]["config"]["members"],
                     "alpha": group[0]["config"]["alpha"],
                     **{k: float(np.mean([s[k] for s in per_run])) for k in per_run[0]}})
    counted = [seconds(r) for r in runs if r["metrics"]]
    return {"rows": sorted(rows, key=_order), "runs_counted": len(counted),
            "sweep_hours": sum(s["total"] for s in counted) / 3600}


def _nan(x: float | None) -> float:
    return float("nan") if x is None else float(x)


def _mean(xs: list) -> float | None:
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def _std(xs: list) -> float | None:
    xs = [x for x in xs if x is not None]
    return float(np.std(xs)) if xs else None


def _pct(x: float | None, ref: float | None) -> float | None:
    return None if x is None or not ref else 100.0 * x / ref


# --- rendering --------------------------------------------------------------------------

def summary_csv(summary: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in summary:
        writer.writerow({k: _csv_value(row.get(k)) for k in SUMMARY_COLUMNS})
    return buf.getvalue()


def _csv_value(x) -> str:
    return "" if x is None else f"{x:.6g}" if isinstance(x, float) else str(x)


def summary_markdown(summary: list[dict], expert_known: bool) -> list[str]:
    success = any(r["success_pct"] is not None for r in summary)
    header = ["configuration", "seeds", "final return", "% of DAgger's return"]
    header += ["% of expert's return"] * expert_known + ["total queries", "% of DAgger's queries"]
    header += ["success %", "lap success %"] * success
    tested = any(r["test_seeds"] for r in summary)
    header += ["test success %"] * tested
    body = []
    for r in summary:
        line = [r["configuration"], str(r["seeds"]),
                _pm(r["final_return_mean"], r["final_return_std"], 1),
                _f(r["pct_of_dagger_return"])]
        line += [_f(r["pct_of_expert_return"])] * expert_known
        line += [_f(r["queries_mean"], 0), _f(r["pct_of_dagger_queries"])]
        if success:
            line += [_pm(r["success_pct"], r["success_std_pct"], 0),
                     _pm(r["lap_success_pct"], r["lap_success_std_pct"], 0)]
        line += [_pm(r["test_success_pct"], r["test_success_std_pct"], 0)] * tested
        body.append(line)
    return _md_table(header, body)


DEFINITIONS = """\
- *final*: the evaluation after the last iteration (the run's `eval_episodes` fixed-seed
  episodes); returns are per-episode means, then mean ± std (population) over seeds.
- *success %*: mean over seeds of the final success rate; ± is the binomial std
  sqrt(p(1-p)/n)·100 with n = all final evaluation episodes of the configuration.
- *lap success %*: share of seeds whose final policy succeeded on ALL its evaluation episodes
  (the paper's Table 1: % of seeds whose final policy completes the lap); ± is
  sqrt(q(1-q)/seeds)·100.
- *queries*: expert labels bought in total (`cumulative_queries` of the last iteration,
  the initial expert episodes included; `loop_queries_mean` in summary.csv and "in the loop"
  in Table 1 leave the initial set out); *% of DAgger's* compares means with the DAgger
  configuration that differs only in the query rule (a ratio of means: with negative
  returns, below 100 is better).
"""


TEST_DEFINITION = """\
- *test success %*: the final policy on `test_episodes` further episodes (seeds below
  `eval_seed`, never rolled out or evaluated during the run; test.json): mean over seeds of
  the success rate, ± the binomial std over all those episodes.
"""


def oneshot_markdown(summary: list[dict], runs: list[dict]) -> list[str]:
    rows = [r for r in summary if r["oneshot_seeds"]]
    waiting = [r["name"] for r in runs if r["status"] == "finished"
               and r["config"].get("oneshot") and not r.get("oneshot")]
    if not rows and not waiting:
        return []
    lines = ["## One-shot: a fresh policy trained once on the final dataset", "",
             f"Paper (empty start): final dataset {PAPER_ONESHOT_SIZE} samples (the authors' "
             f"initial set: {PAPER_INITIAL_SIZE:,}); the fresh policy completes the lap. "
             "*success %*: share of seeds whose fresh policy succeeded on ALL its evaluation "
             "episodes, ± sqrt(p(1-p)/seeds)·100; return: mean ± std over seeds.", ""]
    tested = any(r["oneshot_test_success_pct"] is not None for r in rows)
    lines += _md_table(
        ["configuration", "seeds", "final dataset size", "one-shot success %", "one-shot return",
         *["one-shot test success %"] * tested],
        [[r["configuration"], str(r["oneshot_seeds"]), _f(r["oneshot_dataset_size"], 0),
          _pm(r["oneshot_success_pct"], r["oneshot_success_std_pct"], 0),
          _pm(r["oneshot_return_mean"], r["oneshot_return_std"], 1),
          *[_pm(r["oneshot_test_success_pct"], r["oneshot_test_success_std_pct"], 0)] * tested]
         for r in rows])
    if waiting:
        lines += ["", "Finished but without oneshot.json yet: " + ", ".join(waiting) + "."]
    return lines + [""]


def _dur(seconds: float) -> str:
    return f"{seconds:.1f} s" if seconds < 120 else f"{seconds / 60:.1f} min" \
        if seconds < 7200 else f"{seconds / 3600:.2f} h"


def timing_markdown(times: dict) -> list[str]:
    phases = [*PHASE_NAMES, *[x for x in ("test", "oneshot") if any(r[x] for r in times["rows"])]]
    lines = ["## Phase timings", "",
             "Mean wall time per run of each phase of the loop, summed over its iterations "
             "(`*_seconds` in metrics.csv; test: the final policy's test episodes; oneshot: the "
             "one-shot refit and its evaluation), "
             "over finished runs; start-up and checkpoint writing are not timed.", ""]
    lines += _md_table(["configuration", "runs", *phases, "total"],
                       [[r["configuration"], str(r["runs"]),
                         *[_dur(r[p]) for p in [*phases, "total"]]] for r in times["rows"]])
    return lines + ["", f"Total compute of the sweep: {times['sweep_hours']:.3g} h (the sum of "
                    f"these phases over all {times['runs_counted']} runs with metrics, "
                    "unfinished included).", ""]


def render_markdown(meta: dict, runs: list[dict], summary: list[dict], sweep_dir: Path,
                    expert_return: float | None, plots: list[str],
                    histograms: list[str] = ()) -> str:
    """report.md; ``histograms`` is the label-histogram section (figures.write_histograms)."""
    command = meta.get("command", "")
    source = command.removeprefix("dadagger sweep ").split(" --out")[0] or "<preset-or-file>"
    finished = [r for r in runs if r["status"] == "finished"]
    lines = [f"# Sweep report: {source}", ""]
    if meta.get("description"):
        lines += [meta["description"], ""]
    expert = f" (expert return {expert_return:g})" if expert_return is not None else ""
    lines += [f"Produced by `dadagger sweep {source} --out {sweep_dir}` then "
              f"`dadagger report {sweep_dir}`{expert}.", "",
              f"Runs: {len(finished)} of {len(runs)} finished; tables and plots use finished runs "
              "only.", ""]
    missing = [r for r in runs if r["status"] != "finished"]
    if missing:
        lines += ["Missing or unfinished runs:", ""]
        lines += [f"- {r['name']}: {r['status']}" + (f" ({r['detail']})" if r["detail"] else "")
                  for r in missing]
        lines.append("")
    lines += ["## Definitions", "", DEFINITIONS + TEST_DEFINITION * any(r["test_seeds"] for r in summary)]
    envs = {r["config"]["env"] for r in finished}
    started = [r for r in summary if r["initial_episodes"] > 0]  # Table 1 had an initial set
    table = table1(started) if envs == {CAR_RACING} and started else None
    if envs == {CAR_RACING} and started and not table:
        lines += ["(The paper's Table 1 is left out: the sweep varies keys other than the query "
                  "rule, M and alpha; see the summary.)", ""]
    if table:
        lines += ["## Car Racing: lap success % (the paper's Table 1)", "",
                  "Ours: lap success % ± binomial std over seeds (n seeds); the paper's numbers "
                  "beside ours; mean total expert queries per run.", ""]
        lines += table1_markdown(table) + [""]
    lines += ["## Summary (also in summary.csv)", ""]
    lines += summary_markdown(summary, expert_return is not None) if summary else \
        ["No finished runs yet."]
    lines.append("")
    for name in plots:
        lines += [f"![{name}]({name})", ""]
    lines += claim_markdown(summary, envs, table, expert_return)
    lines += oneshot_markdown(summary, runs) + list(histograms)
    if finished:
        lines += timing_markdown(phase_times(runs))
    return "\n".join(lines)


def write_report(sweep_dir: str | Path, *, expert_return: float | None = None) -> list[Path]:
    """Write report.md, summary.csv, return.png (and success.png where success is defined,
    test_success.png where runs have test episodes, and label_histograms.png where the action
    is 1-D steering)."""
    root = Path(sweep_dir)
    meta, runs = read_sweep_dir(root)
    if expert_return is None:
        expert_return = (meta.get("report") or {}).get("expert_return")
    summary = summarise(runs, expert_return)
    curve_list = curves(runs)
    written, plots = [root / "summary.csv"], []
    written[0].write_text(summary_csv(summary))
    if curve_list:
        success = any(not np.isnan(c["success_mean"]).all() for c in curve_list)
        metrics = ["return", "success"] if success else ["return"]
        for metric in metrics:
            plot_curves(curve_list, root / f"{metric}.png", metric, expert_return)
            plots.append(f"{metric}.png")
    if plot_test_success(summary, root / "test_success.png"):
        plots.append("test_success.png")
    histograms = write_histograms(runs, root / "label_histograms.png")
    if any("label_histograms.png" in line for line in histograms):
        written.append(root / "label_histograms.png")
    markdown = render_markdown(meta, runs, summary, root, expert_return, plots, histograms)
    (root / "report.md").write_text(markdown)
    return [root / "report.md", *written, *(root / p for p in plots)]
