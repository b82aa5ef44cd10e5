"""`dadagger demo`: the tool's point in about a minute: the recommended rule, random querying and
DAgger from the same small start set, their return against the expert labels each bought."""

from __future__ import annotations

from pathlib import Path

from dadagger import rules
from dadagger.experiments.report import read_sweep_dir, write_report
from dadagger.experiments.sweep import Sweep, parse_sweep, run_sweep

EXPERT_RETURN = 6204.2  # half-cheetah-sac over 10 seeded episodes: results/half-cheetah-expert


def demo_sweep(seeds: list[int]) -> Sweep:
    """HalfCheetah-v5 from a 200-step start set, 6 iterations of one 1,000-step roll-out."""
    return parse_sweep({
        "description": "dadagger demo: the recommended rule, random querying and DAgger",
        "base": {"env": "HalfCheetah-v5", "expert": "half-cheetah-sac", "iterations": 6,
                 "initial_steps": 200, "rollout_episodes": 1, "eval_episodes": 3, "num_envs": 3,
                 "hidden": [256, 128], "dropout": 0.1, "members": 10, "alpha": 0.1,
                 "fit": "finetune", "finetune_epochs": 5, "patience": 3},
        "grid": [{"method": [rules.RECOMMENDED, "random", "dagger"]}],
        "seeds": seeds, "report": {"expert_return": EXPERT_RETURN}}, source="demo")


def run_demo(out: Path, *, workers: int, seeds: list[int], echo) -> None:
    outcome = run_sweep(demo_sweep(seeds), out, workers=workers, progress=False, log=lambda _: None)
    if outcome.failed:
        for name, error in outcome.failed.items():
            echo(f"{name}: failed: {error}")
    write_report(out)
    _, runs = read_sweep_dir(out)
    echo(f"{'rule':28} {'seed':>4} {'labels':>7} {'return':>8}  (expert {EXPERT_RETURN:,.0f})")
    for run in runs:
        if run["status"] != "finished":
            continue
        last = run["metrics"][-1]
        echo(f"{rules.label(run['config']):28} {run['config']['seed']:>4} "
             f"{last['cumulative_queries']:>7,} {last['eval_return_mean']:>8,.0f}")
    echo(f"plots and report: {out / 'report.md'}, {out / 'return.png'}")
