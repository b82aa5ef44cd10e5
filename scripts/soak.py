"""Soak check: a long small run killed (SIGKILL) every ``--crash-every`` iterations and resumed
ends identical to the uninterrupted run, with memory and per-iteration time flat. The time is
reported whole and without the fit: each fit passes over the whole dataset, which grows ~20x
over the run by design (``dataset_rows_first`` / ``_last``, means of the first and last 20
iterations).

    python -m scripts.soak --iterations 200 --crash-every 10 --json > results/soak.json

A benchmark, not a test: the figures are ratios measured in one run of this command.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dadagger.config import RunConfig
from dadagger.storage.atomic import atomic_write_json
from dadagger.storage.data import DatasetStore
from dadagger.storage.runstate import RunState

CONFIG: dict[str, Any] = {
    "env": "dadagger/PointMass-v0",
    "expert": "point-mass",
    "method": "dadagger",
    "members": 5,
    "alpha": 0.1,
    "initial_episodes": 1,
    "rollout_episodes": 1,
    "eval_episodes": 2,
    "num_envs": 2,
    "hidden": [16, 16],
    "epochs": 3,
    "fit": "finetune",
    "finetune_epochs": 2,
}


def _child(config: Path, out: Path, resume: bool, crash_at: str | None) -> tuple[int, float]:
    """Run `dadagger run` once; (exit status, its peak resident memory in MiB)."""
    env = {k: v for k, v in os.environ.items() if k != "DADAGGER_CRASH_AT"}
    if crash_at:
        env["DADAGGER_CRASH_AT"] = crash_at
    cmd = [
        sys.executable,
        "-m",
        "dadagger.interfaces.cli",
        "run",
        "--config",
        str(config),
        "--out",
        str(out),
        "--quiet",
        *(["--resume"] if resume else []),
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_maxrss / 1024


def _committed(out: Path) -> RunState:
    state = RunState.read(out)
    if state is None:
        raise SystemExit(f"{out}: no iteration was committed")
    return state


def _metrics(out: Path) -> list[dict]:
    return [
        {k: v for k, v in row.items() if not k.endswith("_seconds")}
        for row in _committed(out).metrics
    ]


def _iteration_seconds(rows: Sequence[dict], *, fit: bool = True) -> np.ndarray:
    """Each iteration's seconds, summed over its phases; ``fit=False`` leaves the fit out, whose
    passes over the whole dataset grow with it by design."""
    return np.array(
        [
            sum(v for k, v in r.items() if k.endswith("_seconds") and (fit or k != "fit_seconds"))
            for r in rows
        ]
    )


def soak(iterations: int, crash_every: int, root: Path) -> dict:
    config = root / "config.json"
    atomic_write_json(config, RunConfig.from_dict({**CONFIG, "iterations": iterations}).to_dict())
    start = time.perf_counter()
    status, straight_rss = _child(config, root / "straight", False, None)
    if status:
        raise SystemExit(f"the uninterrupted run failed with exit status {status}")
    straight_seconds = time.perf_counter() - start
    crashed, restarts, rss = root / "crashed", 0, []
    status, peak = _child(config, crashed, False, f"commit:{crash_every}")
    rss.append(peak)
    while status != 0:
        if status != -9:
            raise SystemExit(f"a resumed segment failed with exit status {status}")
        restarts += 1
        status, peak = _child(config, crashed, True, f"commit:{crash_every}")
        rss.append(peak)
    a, b = DatasetStore(root / "straight" / "dataset"), DatasetStore(crashed / "dataset")
    same = a.checksum() == b.checksum() and _metrics(root / "straight") == _metrics(crashed)
    rows = _committed(crashed).metrics[1:]  # after iteration 0
    per_iteration, but_fit = _iteration_seconds(rows), _iteration_seconds(rows, fit=False)
    sizes = np.array([r["dataset_size"] for r in rows])
    k = max(1, min(20, len(per_iteration) // 4))
    return {
        "iterations": iterations,
        "crash_every": crash_every,
        "kills": restarts,
        "identical_to_uninterrupted": bool(same),
        "dataset_rows": len(b),
        "uninterrupted_seconds": round(straight_seconds, 1),
        "uninterrupted_peak_rss_mib": round(straight_rss, 1),
        "segment_peak_rss_mib_first": round(rss[0], 1),
        "segment_peak_rss_mib_last": round(rss[-1], 1),
        "segment_peak_rss_last_over_first": round(rss[-1] / rss[0], 3),
        "iteration_seconds_first": round(float(per_iteration[:k].mean()), 4),
        "iteration_seconds_last": round(float(per_iteration[-k:].mean()), 4),
        "iteration_seconds_last_over_first": round(
            float(per_iteration[-k:].mean() / per_iteration[:k].mean()), 3
        ),
        "iteration_seconds_but_fit_last_over_first": round(
            float(but_fit[-k:].mean() / but_fit[:k].mean()), 3
        ),
        "dataset_rows_first": int(np.mean(sizes[:k])),
        "dataset_rows_last": int(np.mean(sizes[-k:])),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--crash-every", type=int, default=10)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if args.iterations < 1 or args.crash_every < 1:
        parser.error("--iterations and --crash-every must be >= 1")
    with tempfile.TemporaryDirectory() as tmp:
        result = soak(args.iterations, args.crash_every, Path(tmp))
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))


if __name__ == "__main__":
    main()
