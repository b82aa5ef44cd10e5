"""Iterations (one roll-out and one fit each) each half-cheetah-paper configuration took to its
first evaluation at 80% of the expert, from a runs.csv: every iteration buys alpha x 1,000
labels (1,000-step episodes; DAgger: all 1,000) after the start set, so iterations =
(labels_to_80pct_expert - start_labels) / (1,000 alpha). Mean ± s.e. over seeds, and each
against DAgger by the report's test (beyond twice the combined s.e.).

    python results/half-cheetah-paper/iterations_to_80.py results/half-cheetah-paper/runs.csv
"""

from __future__ import annotations

import csv
import math
import re
import sys

from dadagger.experiments.stats import se, versus

EPISODE_STEPS = 1000


def main(path: str) -> None:
    per: dict[str, list[float]] = {}
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        if r["status"] != "finished" or not r["labels_to_80pct_expert"]:
            continue
        alpha = 1.0 if r["method"] == "dagger" else float(r["alpha"])
        steps = (float(r["labels_to_80pct_expert"]) - float(r["start_labels"])) / alpha
        per.setdefault(re.sub(r"-s\d+$", "", r["name"]), []).append(steps / EPISODE_STEPS)
    ref = per["dagger"]
    for name, its in per.items():
        mean, err = sum(its) / len(its), se(its)
        verdict = versus(mean, err, sum(ref) / len(ref), se(ref))
        shown = "" if err is None or math.isnan(err) else f" ± {err:.1f}"
        print(f"{name:20} n={len(its)}  {mean:.1f}{shown} iterations  ({verdict} DAgger's)")


if __name__ == "__main__":
    main(sys.argv[1])
