"""The demo's reading from the committed curves.csv alone: per rule, the labels to reach a return
of 95 (of the corridor's 100) and the return at equal label counts, each against random querying
paired by seed (a seed gives every rule the same start set and evaluation episodes): mean ± s.e.
over seeds of the per-seed differences.

    python results/demo/paired.py results/demo/curves.csv results/demo/runs.csv

The label counts are the report's equal-label points (``efficiency.label_points``): from the
start set to the smallest final label count of any run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from dadagger.experiments.curves import read_curves
from dadagger.experiments.efficiency import POINTS, labels_to_reach, return_curve, value_at
from dadagger.experiments.records import RECOMMENDED
from dadagger.experiments.stats import se

REACHED = 95.0
ITERATIONS = (2, 4)  # per iteration (one fit each), as return.png's left panel


def pm(values: list[float], digits: int = 1) -> str:
    err = se(values)
    return f"{np.mean(values):+.{digits}f}" + ("" if err is None else f" ± {err:.{digits}f}")


def main(path: str | Path, runs_csv: str | Path) -> None:
    runs = read_curves(Path(path).read_text(), Path(runs_csv).read_text())
    runs = [r for r in runs if r["status"] == "finished"]  # as the report: finished runs only
    by_rule: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
    for run in runs:
        by_rule.setdefault(run["config"]["method"], {})[run["config"]["seed"]] = return_curve(run)
    curves = [c for rule in by_rule.values() for c in rule.values()]
    start = max(x[0] for x, _ in curves)
    horizon = min(x[-1] for x, _ in curves)
    points = sorted({round(start + (horizon - start) * k / POINTS) for k in range(1, POINTS + 1)})
    random = by_rule["random"]
    print(f"labels to reach {REACHED:g}; return at {', '.join(map(str, points))} labels")
    for rule, seeds in by_rule.items():
        reach = {s: labels_to_reach(x, y, REACHED)[0] for s, (x, y) in seeds.items()}
        got = [v for v in reach.values() if v is not None]
        line = f"{rule:9} n={len(seeds)}  reach {len(got)}/{len(seeds)}"
        line += (
            f" at {np.mean(got):,.1f}" + (f" ± {se(got):.1f}" if len(got) > 1 else "")
            if got
            else ""
        )
        if rule != "random":
            rand = {s: labels_to_reach(*random[s], REACHED)[0] for s in seeds if s in random}
            both = [
                reach[s] - rand[s] for s in rand if reach[s] is not None and rand[s] is not None
            ]
            line += f"; minus random's, paired ({len(both)} seeds both reach): {pm(both)}"
        print(line)
        per_iteration = [
            f"{i}: {np.mean([x[i] for x, _ in seeds.values()]):,.0f} labels, return "
            f"{np.mean([y[i] for _, y in seeds.values()]):.1f} ± "
            f"{se([float(y[i]) for _, y in seeds.values()]):.1f}"
            for i in ITERATIONS
        ]
        print(f"    by iteration {'; '.join(per_iteration)}")
        if rule == "dagger":  # its evaluations are hundreds of labels apart: its own points
            n = min(len(x) for x, _ in seeds.values())
            for i in range(min(n, 3)):
                labels = [float(x[i]) for x, _ in seeds.values()]
                returns = [float(y[i]) for _, y in seeds.values()]
                print(
                    f"    iteration {i}: {np.mean(labels):,.0f} ± {se(labels):,.0f} labels, "
                    f"return {np.mean(returns):.1f} ± {se(returns):.1f}"
                )
            continue
        others = [("random", random)] * (rule != "random")
        if rule not in (RECOMMENDED, "random"):
            others.append((RECOMMENDED, by_rule[RECOMMENDED]))
        for x in [*points, None]:  # None: the final evaluation
            mine = {s: value_at(*c, x) if x else float(c[1][-1]) for s, c in seeds.items()}
            where = f"at {x}" if x else "final"
            cell = (
                f"    {where}: {np.mean(list(mine.values())):.1f} ± {se(list(mine.values())):.1f}"
            )
            for name, base in others:
                diff = [
                    mine[s] - (value_at(*base[s], x) if x else float(base[s][1][-1]))
                    for s in seeds
                    if s in base
                ]
                ahead, behind = sum(d > 0 for d in diff), sum(d < 0 for d in diff)
                cell += f"; minus {name}'s, paired ({len(diff)} seeds): {pm(diff)}"
                cell += f" (above in {ahead}, below in {behind})"
            print(cell)


if __name__ == "__main__":
    here = Path(__file__).parent
    main(*(sys.argv[1:3] if len(sys.argv) > 2 else [here / "curves.csv", here / "runs.csv"]))
