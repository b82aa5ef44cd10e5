"""`dadagger demo`: the tool's point in about a minute: on a corridor whose sharp corners the
start set barely shows, the recommended rule, random querying and DAgger, return against labels.

The demo is a sweep (rerunning it resumes); its settings and the numbers that chose them are in
``SETTINGS`` below.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dadagger.algorithm import rules
from dadagger.errors import UserError
from dadagger.experiments import records
from dadagger.experiments.efficiency import labels_to_reach, return_curve, value_at
from dadagger.experiments.records import configurations, read_sweep_dir
from dadagger.experiments.report import write_report
from dadagger.experiments.sweep import Sweep, parse_sweep, run_sweep

# Reaching the corridor's end is 100 by construction, and the expert always gets there
# (tests/test_corridor.py).
EXPERT_RETURN = 100.0
REACHED = 95.0  # "labels to reach": the first evaluation at or above this return

# A 120-step start set (about half an episode, two or three corners): its clone drives the
# straights but not every corner (return ~20). Each iteration rolls out two episodes (~450
# states); a rule that picks buys alpha=0.025 of them (~11 labels), DAgger all of them. Measured
# with these settings, seeds 0-11 (CPU, one torch thread per run): labels to reach 95, mean over
# seeds, kcenter 146, sliced 149, dadagger 158 (12/12 seeds each), random 160 (10/12 seeds),
# DAgger 952; the return at 202 labels minus random's, paired by seed: kcenter +6.7 ± 2.3,
# sliced +6.0 ± 2.3, dadagger +5.8 ± 1.8 (s.e.), at 153 labels +19.8, +15.0, +16.0. On fresh
# seeds (12-21) with these settings: results/demo/README.md.
SETTINGS: dict = {
    "env": "dadagger/Corridor-v0",
    "expert": "corridor",
    "iterations": 12,
    "initial_steps": 120,
    "rollout_episodes": 2,
    "eval_episodes": 10,
    "num_envs": 10,
    "hidden": [64, 64],
    "activation": "tanh",  # the recipe its evidence was made with (before issue #26)
    "lr_schedule": "constant",
    "dropout": 0.1,
    "members": 10,
    "alpha": 0.025,
    "epochs": 200,
    "fit": "finetune",
    "finetune_epochs": 20,
    "patience": 10,
}


DEFAULT_METHODS = tuple(dict.fromkeys([records.RECOMMENDED, "random", "dagger"]))


def parse_seeds(text: str) -> list[int]:
    """``--seeds``: a count N (seeds 0..N-1), a range ``A-B`` (A..B inclusive) or a list
    ``A,B,...``.

    Examples:
        >>> parse_seeds("3"), parse_seeds("12-14"), parse_seeds("4,7")
        ([0, 1, 2], [12, 13, 14], [4, 7])
    """
    try:
        if "," in text:
            seeds = [int(s) for s in text.split(",")]
        elif "-" in text.strip().lstrip("-"):
            first, last = (int(s) for s in text.split("-", 1))
            seeds = list(range(first, last + 1))
        else:
            seeds = list(range(int(text)))
    except ValueError:
        raise UserError(f"--seeds {text!r}: give N, A-B or A,B,...") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) < len(seeds):
        raise UserError(f"--seeds {text!r}: at least one seed, none negative, none twice")
    return seeds


def seeds_text(seeds: list[int]) -> str:
    """The shortest ``--seeds`` that gives ``seeds`` (``parse_seeds``'s inverse)."""
    if seeds == list(range(len(seeds))):
        return str(len(seeds))
    if seeds == list(range(seeds[0], seeds[-1] + 1)):  # one seed s: "s-s", "s" is a count
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


def demo_sweep(seeds: list[int], methods: tuple[str, ...] = DEFAULT_METHODS) -> Sweep:
    """``methods`` (by default the recommended rule, random querying and DAgger) on
    ``SETTINGS``, once per seed."""
    for method in methods:
        rules.rule_class(method)  # a one-line error naming an unknown rule
    sweep = parse_sweep(
        {
            "description": (
                f"dadagger demo: {', '.join(methods)} on {SETTINGS['env']} from a "
                f"{SETTINGS['initial_steps']}-label start set"
            ),
            "base": SETTINGS,
            "grid": [{"method": list(methods)}],
            "seeds": seeds,
            "report": {"expert_return": EXPERT_RETURN},
        },
        source="demo",
    )
    command = "dadagger demo" + ("" if seeds == [0, 1, 2] else f" --seeds {seeds_text(seeds)}")
    if tuple(methods) != DEFAULT_METHODS:
        command += f" --methods {','.join(methods)}"
    return dataclasses.replace(sweep, command=command)


def summary_lines(out: Path) -> list[str]:
    """One line per rule, means over its finished seeds: labels bought and the final return, the
    return at the label count every rule reached (equal labels), and labels to reach REACHED."""
    _, runs = read_sweep_dir(out)
    confs = configurations(runs)
    if not confs:
        return ["no finished runs"]
    equal = min(float(r["metrics"][-1]["cumulative_queries"]) for c in confs for r in c.runs)
    header = f"{'rule':22} {'seeds':>5} {'labels':>7} {'return':>7} {f'at {equal:,.0f} labels':>15}"
    lines = [f"{header} {f'labels to {REACHED:g}':>15}   (the expert: {EXPERT_RETURN:g})"]
    for c in confs:
        curves = [return_curve(r) for r in c.runs]
        reached = [labels_to_reach(x, y, REACHED)[0] for x, y in curves]
        got = [v for v in reached if v is not None]
        to_reach = (
            f"{np.mean(got):,.0f} ({len(got)}/{len(reached)})"
            if got
            else f"never (0/{len(reached)})"
        )
        lines.append(
            f"{c.name:22} {len(c.runs):>5} {np.mean([x[-1] for x, _ in curves]):>7,.0f} "
            f"{np.mean([y[-1] for _, y in curves]):>7.1f} "
            f"{np.mean([value_at(x, y, equal) for x, y in curves]):>15.1f} {to_reach:>15}"
        )
    return lines


def run_demo(
    out: Path,
    *,
    workers: int,
    seeds: list[int],
    echo: Callable[[str], object],
    methods: tuple[str, ...] = DEFAULT_METHODS,
) -> None:
    outcome = run_sweep(
        demo_sweep(seeds, methods), out, workers=workers, log=lambda _: None
    )  # a bar only
    for name, error in outcome.failed.items():
        echo(f"{name}: failed: {error}")
    write_report(out)
    for line in summary_lines(out):
        echo(line)
    figures = [
        str(out / name) for name in ("label_efficiency.png", "return.png") if (out / name).exists()
    ]
    echo(f"return against labels: {', '.join(figures)}; report: {out / 'report.md'}")
