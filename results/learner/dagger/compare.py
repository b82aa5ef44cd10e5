"""DAgger with the new learner recipe against the old, paired by seed, from this folder's
runs.csv and curves.csv:

    python results/learner/dagger/compare.py

writes dagger.png (return against labels, each recipe's mean ± s.e. over seeds at the label
counts it had) and prints, per recipe, the mean ± the standard error over seeds of the labels to
90% of the expert (first reached, and reached for good), the return at 4,300 and 8,300 labels,
the final return and the compute, and new minus old paired by seed with the paired t-test's
p-value, Holm-adjusted over the four comparisons.
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from dadagger.experiments import stats

HERE = Path(__file__).parent
EXPERT = 6204.2  # results/half-cheetah-expert/
NAMES = {
    "old": "old recipe: MLP 256-128 tanh, 30 epochs a fit",
    "new": "new recipe: MLP 256-256-256 ReLU, 20,000 cosine steps",
}


def _arm(name: str) -> str:
    return "new" if "relu" in name else "old"


def main() -> None:
    with open(HERE / "runs.csv") as fh:
        runs = list(csv.DictReader(fh))
    with open(HERE / "curves.csv") as fh:
        curves = list(csv.DictReader(fh))

    def final(key: str) -> dict[str, dict[int, float]]:
        out: dict[str, dict[int, float]] = {"new": {}, "old": {}}
        for r in runs:
            out[_arm(r["name"])][int(r["seed"])] = float(r[key])
        return out

    def at(labels: int) -> dict[str, dict[int, float]]:
        out: dict[str, dict[int, float]] = {"new": {}, "old": {}}
        for r in curves:
            if int(r["cumulative_queries"]) == labels:
                out[_arm(r["name"])][int(r["seed"])] = float(r["eval_return_mean"])
        return out

    measures = {
        "labels to 90% of the expert": final("labels_to_90pct_expert"),
        "labels to 90% for good": final("labels_to_90pct_expert_stays"),
        "return at 4,300 labels": at(4300),
        "return at 8,300 labels": at(8300),
        "final return (new 8,300 labels, old 16,300)": final("final_return"),
        "compute per run (s)": final("total_seconds"),
    }
    tested = ["labels to 90% of the expert", "labels to 90% for good"]
    tested += ["return at 4,300 labels", "return at 8,300 labels"]
    found = stats.corrected([stats.paired(measures[m]["new"], measures[m]["old"]) for m in tested])
    holm = dict(zip(tested, found, strict=True))
    print("| measure | old recipe | new recipe | new - old, paired | Holm p |")
    print("|---|---|---|---|---|")
    for name, arms in measures.items():
        cells = []
        for arm in ("old", "new"):
            values = list(arms[arm].values())
            cells.append(f"{sum(values) / len(values):,.0f} ± {stats.se(values):,.0f}")
        c = holm.get(name) or stats.paired(arms["new"], arms["old"])
        p = f"{c.p_holm:.4f}" if name in holm else "(not tested)"
        print(f"| {name} | {cells[0]} | {cells[1]} | {c.mean:+,.0f} ± {c.se:,.0f} | {p} |")
    plot(curves)


def plot(curves: list[dict]) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for arm, colour in (("old", "tab:orange"), ("new", "tab:blue")):
        by_labels: dict[int, list[float]] = {}
        for r in curves:
            if _arm(r["name"]) == arm:
                by_labels.setdefault(int(r["cumulative_queries"]), []).append(
                    float(r["eval_return_mean"])
                )
        xs = sorted(by_labels)
        means = [sum(by_labels[x]) / len(by_labels[x]) for x in xs]
        ses = [stats.se(by_labels[x]) or 0.0 for x in xs]
        ax.errorbar(
            xs, means, yerr=ses, marker="o", ms=4, capsize=3, color=colour, label=NAMES[arm]
        )
    ax.axhline(0.9 * EXPERT, color="grey", ls=":", lw=1, label="90% of the expert")
    ax.set_xlabel("cumulative expert labels (a point per DAgger iteration)")
    ax.set_ylabel("eval return (mean ± s.e. over 5 seeds)")
    ax.set_title("DAgger on HalfCheetah-v5, old and new learner recipe")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "dagger.png", dpi=110)


if __name__ == "__main__":
    main()
