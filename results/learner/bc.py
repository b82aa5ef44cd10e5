"""Behaviour-cloning curves of the learner recipe study: return (% of the expert) against the
number of expert labels, per env and recipe, from a report's runs.csv.

    python results/learner/bc.py results/learner/pilot

writes bc.csv (one row per env, recipe and label count: seeds, mean and s.e. over seeds of the
return and of its share of the expert) and bc.png in that folder, and prints the table.
"""

from __future__ import annotations

import csv
import math
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import yaml

DEFAULT = {
    "hidden": "[256, 128]",
    "activation": "tanh",
    "dropout": "0.1",
    "output": "linear",
    "fit_steps": "",
    "lr_schedule": "constant",
    "patience": "3",
}


def recipe(row: dict) -> str:
    """The recipe's difference from the default, in words ("default" for none)."""
    changed = [
        f"{key}={row[key] or 'none'}"
        for key, value in DEFAULT.items()
        if row.get(key, value) != value
    ]
    return ", ".join(changed) or "default"


def _se(xs: list[float]) -> float:
    if len(xs) < 2:
        return math.nan
    mean = sum(xs) / len(xs)
    return math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1) / len(xs))


def table(folder: Path) -> list[dict]:
    experts = yaml.safe_load((folder / "sweep.yaml").read_text())["report"]["expert_return"]
    cells: dict[tuple, list[float]] = defaultdict(list)
    with open(folder / "runs.csv") as fh:
        for row in csv.DictReader(fh):
            if row["status"] == "finished":
                key = (row["env"], recipe(row), int(row["start_labels"]))
                cells[key].append(float(row["final_return"]))
    out = []
    for (env, name, labels), returns in sorted(cells.items()):
        mean, se = sum(returns) / len(returns), _se(returns)
        out.append(
            {
                "env": env,
                "recipe": name,
                "labels": labels,
                "seeds": len(returns),
                "return_mean": round(mean, 1),
                "return_se": round(se, 1),
                "pct_expert_mean": round(100 * mean / experts[env], 1),
                "pct_expert_se": round(100 * se / experts[env], 1),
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
                [r["pct_expert_mean"] for r in pts],
                yerr=[0 if math.isnan(r["pct_expert_se"]) else r["pct_expert_se"] for r in pts],
                marker="o",
                capsize=3,
                label=name,
            )
        ax.set_xscale("log")
        ax.set_xlabel("expert labels (behaviour cloning on the first N steps)")
        ax.set_ylabel("return, % of the expert (mean ± s.e. over seeds)")
        ax.set_title(env)
        ax.axhline(100, color="grey", lw=0.5)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    folder = Path(sys.argv[1])
    rows = table(folder)
    with open(folder / "bc.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, folder / "bc.png")
    print("| env | recipe | labels | seeds | return (mean ± s.e.) | % of expert (mean ± s.e.) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['env']} | {r['recipe']} | {r['labels']:,} | {r['seeds']} | "
            f"{r['return_mean']:,.0f} ± {r['return_se']:,.0f} | "
            f"{r['pct_expert_mean']:.0f} ± {r['pct_expert_se']:.0f} |"
        )


if __name__ == "__main__":
    main()
