"""Each rule's mean capture minus a baseline rule's, paired by run (seed): the mean of the
per-run differences ± its standard error over runs, from a screen's screen.csv. A run's capture is
its mean over iterations, as screen.md's summary takes it.

    python results/screen/paired.py results/screen/hopper dadagger novelty
"""

import csv
import math
import sys
from pathlib import Path

import numpy as np

folder, baselines = Path(sys.argv[1]), sys.argv[2:]
by_rule: dict[str, dict[str, list[float]]] = {}
with (folder / "screen.csv").open() as f:
    for row in csv.DictReader(f):
        if row["draw"] == "" and row["capture"] not in ("", "nan"):
            by_rule.setdefault(row["rule"], {}).setdefault(row["run"], []).append(
                float(row["capture"])
            )
means = {rule: {run: float(np.mean(c)) for run, c in per.items()} for rule, per in by_rule.items()}
print("| rule | " + " | ".join(f"minus {b}" for b in ["random (expectation)", *baselines]) + " |")
print("|---|" + "---|" * (1 + len(baselines)))
for rule, per in means.items():
    cells = []
    for base in ["random (expectation)", *baselines]:
        runs = sorted(set(per) & set(means[base]))
        d = np.array([per[r] - means[base][r] for r in runs])
        se = float(np.std(d, ddof=1)) / math.sqrt(len(d)) if len(d) > 1 else math.nan
        cells.append(f"{d.mean():+.3f} ± {se:.3f}")
    print(f"| {rule} | " + " | ".join(cells) + " |")
