"""The replay screen's summary and what it writes: per rule the mean capture with its standard
error, screen.csv, screen_summary.csv, screen.md and screen.png (:mod:`.screen` measures).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from dadagger.experiments import stats
from dadagger.experiments.report import csv_text
from dadagger.experiments.screen import EXPECTED, Screen
from dadagger.experiments.text import md_table, num, pm
from dadagger.storage.atomic import atomic_write_bytes

# screen.csv: one row per run, iteration and rule; screen_summary.csv: one per rule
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
    "ceiling",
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
    "ceiling_mean",
    "selected_share_mean",
    "error_share_mean",
]


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per rule (and per random draw, and random's draws together): the mean capture
    over iterations (over runs of those means, with 2 or more runs), its standard error
    (seed-level: over the runs' means; iteration-level with one run), random's exact standard
    deviation and the ceiling (the capture of the states of largest error) at the rule's
    selection sizes, and the mean shares."""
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
                "params": {k: v for k, v in draws[0]["params"].items() if k != "stream"},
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
    means, variances, captures, ceilings = [], [], [], []
    for run_rows in by_run.values():
        c = np.array([r["capture"] for r in run_rows], float)
        sd = np.array([r["random_sd"] for r in run_rows], float)
        ok = ~np.isnan(c)
        captures += c[ok].tolist()
        means.append(float(np.mean(c[ok])) if ok.any() else math.nan)
        ceilings.append(float(np.mean([r["ceiling"] for r in run_rows])) if ok.any() else math.nan)
        variances.append(float(np.sum(sd[ok] ** 2)) / max(int(ok.sum()), 1) ** 2)
    known = [m for m in means if not math.isnan(m)]
    se: float | None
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
        "ceiling_mean": float(np.nanmean(ceilings)) if known else math.nan,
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
    atomic_write_bytes(paths[0], csv_text(result.rows, COLUMNS, _cell).encode())
    atomic_write_bytes(paths[1], csv_text(summarise(result.rows), SUMMARY_COLUMNS, _cell).encode())
    atomic_write_bytes(paths[2], markdown(result).encode())
    plot(result, paths[3])
    return paths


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
    summary = summarise(result.rows)
    for s in summary:
        if s["draw"] is not None and len([t for t in summary if t["draw"] is not None]) > 1:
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
                num(s["ceiling_mean"], 3),
                num(100 * s["selected_share_mean"], 1),
                str(s["iterations"]),
            ]
        )
    return md_table(
        [
            "rule",
            "capture (mean ± s.e.)",
            "± is",
            "random s.d.",
            "ceiling",
            "% selected",
            "iterations",
        ],
        body,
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
        "(conditional on these states: a screen, not the benchmark's test). "
        "**ceiling**: the capture of the states of largest error at the rule's selection sizes, "
        "as a rule that knew the expert's answers would pick them: the most any rule selecting "
        "as many states could capture here (a rule that selects fewer states has a higher "
        "one).",
        "",
        *summary_table(result),
        "",
        "## Capture by iteration (mean over runs)",
        "",
        *_by_iteration(result, iterations),
        "",
        "## Capture by run (mean over iterations: the seed-level standard error's samples)",
        "",
        *_by_run(result),
        "",
        "## Notes",
        "",
        *[f"- {n}" for n in [*result.notes, *_notes(result)]],
        "",
    ]
    return "\n".join(lines)


def _by_iteration(result: Screen, iterations: list[int]) -> list[str]:
    body = []
    for label, per in _curves(result).items():
        body.append([label, *(num(per.get(i), 3) for i in iterations)])
    return md_table(["rule", *map(str, iterations)], body)


def _by_run(result: Screen) -> list[str]:
    cells: dict[str, dict[str, list[float]]] = {}
    for r in result.rows:
        if r["draw"] in (None, 0) and not math.isnan(r["capture"]):
            label = r["rule"] if r["draw"] is None else "random (draw 0)"
            cells.setdefault(label, {}).setdefault(r["run"], []).append(r["capture"])
    body = [
        [label, *(num(float(np.mean(per[run])), 3) if run in per else "" for run in result.runs)]
        for label, per in cells.items()
    ]
    return md_table(["rule", *result.runs], body)


def _curves(result: Screen, column: str = "capture") -> dict[str, dict[int, float]]:
    """Per rule (random's first draw standing for its draws), the mean of ``column`` over runs
    at each iteration."""
    cells: dict[str, dict[int, list[float]]] = {}
    for r in result.rows:
        if r["draw"] not in (None, 0) or math.isnan(r["capture"]):
            continue
        label = r["rule"] if r["draw"] is None else "random (draw 0)"
        cells.setdefault(label, {}).setdefault(r["iteration"], []).append(r[column])
    return {k: {i: float(np.mean(v)) for i, v in per.items()} for k, per in cells.items()}


def plot(result: Screen, path: Path) -> None:
    """Capture against iteration, one line per rule (means over runs), with random's
    expectation (1), its exact ±2 s.d. band and the ceiling at alpha."""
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
    top = _curves(result, "ceiling").get(EXPECTED, {})
    ax.plot(x, [top.get(i, np.nan) for i in x], "k:", lw=1.4, label="ceiling at alpha")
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


def _notes(result: Screen) -> list[str]:
    """What the scores were, how the expert answered again, and whether the screen reproduced
    the run's own rule (its selection; its online capture where diagnose_missed measured it)."""
    rows, cfg = result.rows, result.config
    sources = sorted({r["scores_source"] for r in rows if r["scores_source"] != "none"})
    own = [r for r in rows if r["own_rule"]]
    notes = [f"scores: {', '.join(sources)}"] if sources else []
    notes.append(
        f"expert {result.expert}: re-asked about the states the run queried, it answered within "
        f"{result.label_gap:.2g} of the action range of the labels the run recorded"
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
            gap = max(
                (abs(a - b) for a, b in online if not (math.isnan(a) or math.isnan(b))),
                default=math.nan,
            )
            notes.append(
                f"its online capture (error_capture / share queried, diagnose_missed) against the "
                f"screen's: largest difference {gap:.2g} over {len(online)} iterations"
            )
    return notes
