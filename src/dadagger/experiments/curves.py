"""curves.csv: every run's per-iteration figures, one row per (run, iteration), so that each
figure of a report (return and success against iterations and labels, the label efficiency, the
missed shares) can be recomputed from committed files without the run directories; shots.csv
likewise holds the one-shot refits at fixed label counts (``oneshot_labels``), one row per (run,
label count).

Pure functions of run records (``records``); ``read_curves`` gives the rows back as run records
that ``efficiency`` and ``report.summarise`` take.

Examples:
    >>> run = {"name": "random-s0", "status": "finished", "config": {"env": "E",
    ...        "method": "random", "seed": 0}, "metrics": [{"iteration": 0,
    ...        "cumulative_queries": 120, "eval_return_mean": 21.04567891}]}
    >>> print(curves_csv([run]), end="")
    name,env,method,seed,iteration,cumulative_queries,eval_return_mean
    random-s0,E,random,0,0,120,21.0457
"""

from __future__ import annotations

import csv
import io
import json

from dadagger.experiments.records import PHASE_NAMES, parse_metrics, varying_keys

# metrics.csv's columns that a reading quotes or a figure draws, at the digits they need: returns
# and shares to 6 significant digits (the AUC and the equal-label returns recompute to 1e-5),
# seconds to 4; per-step data (scores, losses) stays in the run directories
ITERATION_COLUMNS = {
    "cumulative_queries": None,
    "queries": None,
    "visited_states": None,
    "dataset_size": None,
    "eval_return_mean": 6,
    "eval_success_rate": 6,
    "eval_episode_length": 6,
    "wrong_share": 6,
    "missed_wrong_share": 6,
    "error_capture": 6,
    **{f"{phase}_seconds": 4 for phase in PHASE_NAMES},
}


def curves_rows(runs: list[dict]) -> list[dict]:
    """One row per iteration of every run with metrics: its name, env, method, seed, the config
    keys the sweep varies, then ``ITERATION_COLUMNS`` where any run has them."""
    keys = varying_keys(runs)
    present = [
        col
        for col in ITERATION_COLUMNS
        if any(m.get(col) is not None for r in runs if r["config"] for m in r["metrics"])
    ]
    out = []
    for run in (r for r in runs if r["config"]):
        cfg = run["config"]
        head = {"name": run["name"], "env": cfg["env"], "method": cfg["method"]}
        head |= {"seed": cfg["seed"], **{k: cfg.get(k) for k in keys}}
        for m in run["metrics"]:
            out.append({**head, "iteration": m["iteration"], **{c: m.get(c) for c in present}})
    return out


def _cell(column: str, x: object) -> str:
    if x is None:
        return ""
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, (list, dict)):
        return json.dumps(x, sort_keys=True)
    digits = ITERATION_COLUMNS.get(column)
    if isinstance(x, float):
        return f"{x:.{digits or 6}g}"
    return str(x)


def curves_csv(runs: list[dict]) -> str:
    rows = curves_rows(runs)
    columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(c, row.get(c)) for c in columns])
    return buf.getvalue()


SHOT_COLUMNS = ["labels", "iteration", "eval_return_mean", "eval_success_rate", "seconds"]


def shots_csv(runs: list[dict]) -> str:
    """One row per one-shot refit of every run: its name, env, method, seed, the keys the sweep
    varies, then ``SHOT_COLUMNS``."""
    keys = varying_keys(runs)
    rows = []
    for run in (r for r in runs if r["config"]):
        cfg = run["config"]
        head = {"name": run["name"], "env": cfg["env"], "method": cfg["method"]}
        head |= {"seed": cfg["seed"], **{k: cfg.get(k) for k in keys}}
        rows += [{**head, **{c: s.get(c) for c in SHOT_COLUMNS}} for s in run.get("shots") or []]
    columns = [*(rows[0] if rows else {"name": None}), *([] if rows else SHOT_COLUMNS)]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(c, row.get(c)) for c in columns])
    return buf.getvalue()


def read_shots(text: str, runs: list[dict]) -> list[dict]:
    """``runs`` (run records, e.g. from ``read_curves``) with ``shots`` from shots.csv's text."""
    by_name: dict[str, list[dict]] = {}
    for row in csv.DictReader(io.StringIO(text)):
        shot = {c: _decode(row[c]) for c in SHOT_COLUMNS}
        by_name.setdefault(row["name"], []).append(shot)
    return [{**run, "shots": by_name.get(run["name"], [])} for run in runs]


def read_curves(text: str, runs_csv: str | None = None) -> list[dict]:
    """curves.csv's text as run records ``{name, config, metrics, status}``: ``config`` holds the
    columns before ``iteration`` (env, method, seed, the keys that vary; JSON cells decoded),
    ``metrics`` the rest; ``status`` is runs.csv's where its text is given, else "finished"."""
    reader = csv.DictReader(io.StringIO(text))
    columns = list(reader.fieldnames or [])
    split = columns.index("iteration")
    config_cols, metric_cols = columns[1:split], columns[split:]
    status = {}
    if runs_csv is not None:
        status = {r["name"]: r["status"] for r in csv.DictReader(io.StringIO(runs_csv))}
    by_name: dict[str, dict] = {}
    lines: dict[str, list[str]] = {}
    for row in reader:
        name = row["name"]
        if name not in by_name:
            by_name[name] = {
                "name": name,
                "config": {c: _decode(row[c]) for c in config_cols},
                "status": status.get(name, "finished"),
                "detail": "",
            }
            lines[name] = [",".join(metric_cols)]
        lines[name].append(",".join(row[c] for c in metric_cols))
    for name, run in by_name.items():
        run["metrics"] = parse_metrics("\n".join(lines[name]) + "\n")
    return list(by_name.values())


def _decode(cell: str) -> object:
    if cell == "":
        return None
    try:
        return json.loads(cell)
    except ValueError:
        return cell
