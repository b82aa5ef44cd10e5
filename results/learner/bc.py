"""Behaviour-cloning curves of the learner recipe study: return (% of the expert) against the
number of expert labels, per env and recipe, from a report's runs.csv.

    python results/learner/bc.py results/learner/pilot

writes bc.csv (one row per env, recipe and label count: seeds, the mean and s.e. over seeds of
the return's share of the expert's, or of the success rate where the env has no expert return)
and bc.png in that folder, and prints the table. The recipe is read from each run's config in
sweep.yaml, against the default learner of round 1.

    python results/learner/bc.py results/learner/confirm --baseline "patience=none"

also writes paired.csv: each other recipe minus the baseline recipe (named as in the table),
paired by seed in each env and label count, with the paired t-test's p-value, Holm-adjusted over
every comparison in the folder, and the smallest difference that test detects with 80% power.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import yaml

from dadagger.config import RunConfig
from dadagger.experiments import stats

DEFAULT = {
    "hidden": [256, 128],
    "activation": "tanh",
    "dropout": 0.1,
    "output": "linear",
    "fit_steps": None,
    "lr_schedule": "constant",
    "patience": 3,
    "weight_decay": 0.0,
}


def _shown(value) -> str:
    if value is None:
        return "none"
    if isinstance(value, float):
        return f"{value:g}"
    return json.dumps(value) if isinstance(value, list) else str(value)


def recipe(config: dict) -> str:
    """The recipe's difference from the default learner, in words ("default" for none)."""
    changed = [
        f"{key}={_shown(config[key])}" for key, value in DEFAULT.items() if config[key] != value
    ]
    return ", ".join(changed) or "default"


def _se(xs: list[float]) -> float:
    if len(xs) < 2:
        return math.nan
    mean = sum(xs) / len(xs)
    return math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1) / len(xs))


def per_seed(folder: Path) -> tuple[dict[tuple, dict[int, float]], dict[str, float]]:
    """{(env, recipe, labels): {seed: the measure}} over the finished runs, and the expert
    returns: the return's share of the expert's (``report.expert_return``), or the success rate
    in % where the sweep gives the env no expert return (Meta-World: its episodes end at
    success, so success is the measure)."""
    sweep = yaml.safe_load((folder / "sweep.yaml").read_text())
    experts = (sweep.get("report") or {}).get("expert_return") or {}
    configs = sweep["runs"]
    cells: dict[tuple, dict[int, float]] = defaultdict(dict)
    with open(folder / "runs.csv") as fh:
        for row in csv.DictReader(fh):
            if row["status"] == "finished":
                config = RunConfig.from_dict(configs[row["name"]]).to_dict()
                key = (row["env"], recipe(config), int(row["start_labels"]))
                cells[key][int(row["seed"])] = (
                    100 * float(row["final_return"]) / experts[row["env"]]
                    if row["env"] in experts
                    else 100 * float(row["final_success_rate"])
                )
    return cells, experts


def paired_rows(folder: Path, baseline: str) -> list[dict]:
    """Each recipe other than ``baseline`` minus ``baseline``, paired by seed per env and label
    count; Holm over all of them."""
    cells, experts = per_seed(folder)
    keys = [k for k in sorted(cells) if k[1] != baseline and (k[0], baseline, k[2]) in cells]
    found = [stats.paired(cells[k], cells[(k[0], baseline, k[2])]) for k in keys]
    found = stats.corrected(found)
    out = []
    for (env, name, labels), c in zip(keys, found, strict=True):
        base, mine = cells[(env, baseline, labels)], cells[(env, name, labels)]
        diffs = [mine[s] - base[s] for s in base if s in mine]
        sd = float(np.std(diffs, ddof=1)) if len(diffs) > 1 else math.nan
        out.append(
            {
                "env": env,
                "recipe": name,
                "baseline": baseline,
                "labels": labels,
                "measure": "% of expert" if env in experts else "success %",
                "seeds": c.n,
                "difference": round(c.mean, 1),
                "se": round(c.se, 1),
                "p": round(c.p, 4),
                "p_holm": round(c.p_holm, 4) if c.p_holm is not None else math.nan,
                "verdict": c.verdict(),
                "detectable": round(stats.detectable(sd, c.n, len(found)), 1),
            }
        )
    return out


def table(folder: Path) -> list[dict]:
    """Per (env, recipe, labels): the seeds' mean and s.e. of the return's share of the expert's
    (``report.expert_return``), or of the success rate in % where the sweep gives the env no
    expert return (Meta-World: its episodes end at success, so success is the measure)."""
    sweep = yaml.safe_load((folder / "sweep.yaml").read_text())
    experts = (sweep.get("report") or {}).get("expert_return") or {}
    configs = sweep["runs"]
    cells: dict[tuple, list[float]] = defaultdict(list)
    with open(folder / "runs.csv") as fh:
        for row in csv.DictReader(fh):
            if row["status"] == "finished":
                config = RunConfig.from_dict(configs[row["name"]]).to_dict()
                key = (row["env"], recipe(config), int(row["start_labels"]))
                ret = float(row["final_return"])
                value = (
                    100 * ret / experts[row["env"]]
                    if row["env"] in experts
                    else 100 * float(row["final_success_rate"])
                )
                cells[key].append((ret, value))
    out = []
    for (env, name, labels), pairs in sorted(cells.items()):
        returns, values = [r for r, _ in pairs], [v for _, v in pairs]
        out.append(
            {
                "env": env,
                "recipe": name,
                "labels": labels,
                "seeds": len(values),
                "return_mean": round(sum(returns) / len(returns), 1),
                "return_se": round(_se(returns), 1),
                "measure": "% of expert" if env in experts else "success %",
                "mean": round(sum(values) / len(values), 1),
                "se": round(_se(values), 1),
            }
        )
    return out


def plot(rows: list[dict], path: Path) -> None:
    envs = list(dict.fromkeys(r["env"] for r in rows))
    fig, axes = plt.subplots(1, len(envs), figsize=(6 * len(envs), 4), squeeze=False)
    for ax, env in zip(axes[0], envs, strict=True):
        mine = [r for r in rows if r["env"] == env]
        for name in dict.fromkeys(r["recipe"] for r in mine):
            pts = [r for r in mine if r["recipe"] == name]
            ax.errorbar(
                [r["labels"] for r in pts],
                [r["mean"] for r in pts],
                yerr=[0 if math.isnan(r["se"]) else r["se"] for r in pts],
                marker="o",
                capsize=3,
                label=name,
            )
        ax.set_xscale("log")
        ax.set_xlabel("expert labels (behaviour cloning on the first N steps)")
        ax.set_ylabel(f"{mine[0]['measure']} (mean ± s.e. over seeds)")
        ax.set_title(env)
        ax.axhline(100, color="grey", lw=0.5)
    legend = {}  # one legend under the plots: the recipes' names are long
    for ax in axes[0]:
        legend |= dict(zip(*reversed(ax.get_legend_handles_labels()), strict=True))
    fig.set_figheight(4 + 0.22 * len(legend))
    fig.legend(legend.values(), legend.keys(), loc="lower center", fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.22 * len(legend) / fig.get_figheight() + 0.02, 1, 1))
    fig.savefig(path, dpi=110)


def _write(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def main() -> None:
    folder = Path(sys.argv[1])
    baseline = sys.argv[3] if len(sys.argv) > 3 and sys.argv[2] == "--baseline" else None
    rows = table(folder)
    _write(rows, folder / "bc.csv")
    plot(rows, folder / "bc.png")
    print("| env | recipe | labels | seeds | return (mean ± s.e.) | measure | mean ± s.e. |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['env']} | {r['recipe']} | {r['labels']:,} | {r['seeds']} | "
            f"{r['return_mean']:,.0f} ± {r['return_se']:,.0f} | {r['measure']} | "
            f"{r['mean']:.0f} ± {r['se']:.0f} |"
        )
    if baseline is None:
        return
    pairs = paired_rows(folder, baseline)
    if not pairs:
        names = sorted({r["recipe"] for r in rows})
        sys.exit(f"--baseline {baseline!r}: no other recipe shares its cells; recipes: {names}")
    _write(pairs, folder / "paired.csv")
    print(f"\nminus {baseline}, paired by seed (Holm over {len(pairs)}):\n")
    print(
        "| env | labels | measure | seeds | difference ± s.e. | p | Holm p | verdict | detectable |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in pairs:
        print(
            f"| {r['env']} | {r['labels']:,} | {r['measure']} | {r['seeds']} | "
            f"{r['difference']:+.1f} ± {r['se']:.1f} | {r['p']:.4f} | {r['p_holm']:.4f} | "
            f"{r['verdict']} | {r['detectable']:.1f} |"
        )


if __name__ == "__main__":
    main()
