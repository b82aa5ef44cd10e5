"""`dadagger demo`: end to end on shrunken settings (every line, file and a resume), and on its
own settings the recommended rule beating random querying at equal labels (the learning tier)."""

from __future__ import annotations

import numpy as np
import pytest

from dadagger.errors import UserError
from dadagger.experiments import demo
from dadagger.experiments.efficiency import return_curve, value_at
from dadagger.experiments.records import RECOMMENDED, configurations, read_sweep_dir
from dadagger.interfaces.cli import main

TINY = {
    "iterations": 1,
    "initial_steps": 30,
    "rollout_episodes": 1,
    "eval_episodes": 2,
    "num_envs": 2,
    "hidden": [8],
    "members": 3,
    "epochs": 2,
    "finetune_epochs": 1,
}


def invoke(capsys, *args: str) -> tuple[int, str]:
    with pytest.raises(SystemExit) as stop:
        main(list(args))
    return stop.value.code, capsys.readouterr().out


def test_demo_runs_end_to_end_and_resumes(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(demo, "SETTINGS", demo.SETTINGS | TINY)
    out = tmp_path / "demo"
    code, printed = invoke(capsys, "demo", "--out", str(out), "--seeds", "2", "--workers", "2")
    assert code == 0, printed
    lines = printed.splitlines()
    assert lines[0].split()[:4] == ["rule", "seeds", "labels", "return"]
    # rule name, then seeds, labels, return, return at equal labels, labels to reach (2 words)
    rows = {line.split()[0]: line.split()[-6:] for line in lines[1:4]}
    assert set(rows) == {RECOMMENDED, "random", "dagger"}, printed
    assert all(row[0] == "2" for row in rows.values()), printed
    for name in ("report.md", "label_efficiency.png", "return.png", "summary.csv"):
        assert (out / name).is_file(), name
    assert "label_efficiency.png" in lines[-1] and "report.md" in lines[-1]
    md = (out / "report.md").read_text()  # the command the user ran, not a sweep of that name
    assert f"Produced by `dadagger demo --seeds 2 --out {out}` then `dadagger report {out}`" in md
    # DAgger labels every state it visits, the others alpha of them: it bought the most
    labels = {name: int(row[1].replace(",", "")) for name, row in rows.items()}
    assert labels["dagger"] > max(labels[RECOMMENDED], labels["random"]), labels
    metrics = sorted(out.glob("runs/*/metrics.csv"))
    assert len(metrics) == 6
    stamps = [p.stat().st_mtime_ns for p in metrics]
    code, again = invoke(capsys, "demo", "--out", str(out), "--seeds", "2")  # nothing left to run
    assert code == 0 and again.splitlines()[:4] == lines[:4]
    assert [p.stat().st_mtime_ns for p in metrics] == stamps


def test_demo_refuses_no_seeds(capsys):
    code, _ = invoke(capsys, "demo", "--seeds", "0")
    assert code != 0


@pytest.mark.parametrize("bad", ["0", "x", "3-1", "1,1", "-2"])
def test_demo_seeds_are_a_count_a_range_or_a_list(bad):
    assert demo.parse_seeds("10") == list(range(10))
    assert demo.parse_seeds("12-21") == list(range(12, 22))
    assert demo.parse_seeds("3,5") == [3, 5]
    for seeds in ([0, 1, 2], [12, 13, 14, 15], [3, 5], [7]):
        assert demo.parse_seeds(demo.seeds_text(seeds)) == seeds
    with pytest.raises(UserError):
        demo.parse_seeds(bad)


def test_demo_on_fresh_seeds_and_more_rules_names_its_command(tmp_path, capsys, monkeypatch):
    """Fresh seeds and every rule the reading compares, in one sweep whose report names the
    command that made it."""
    monkeypatch.setattr(demo, "SETTINGS", demo.SETTINGS | TINY)
    out = tmp_path / "demo"
    args = ["--seeds", "12-13", "--methods", "kcenter,sliced,random,dagger"]
    code, printed = invoke(capsys, "demo", "--out", str(out), *args)
    assert code == 0, printed
    rows = {line.split()[0] for line in printed.splitlines()[1:5]}
    assert rows == {"kcenter", "sliced", "random", "dagger"}, printed
    seeds = {p.name.rsplit("-s", 1)[1] for p in (out / "runs").iterdir()}
    assert seeds == {"12", "13"}
    md = (out / "report.md").read_text()
    assert f"`dadagger demo --seeds 12-13 --methods kcenter,sliced,random,dagger --out {out}`" in md
    assert (out / "curves.csv").is_file()
    code, _ = invoke(capsys, "demo", "--out", str(tmp_path / "x"), "--methods", "nosuch")
    assert code != 0


@pytest.mark.learning
def test_on_the_demo_task_the_recommended_rule_beats_random_at_equal_labels(tmp_path):
    """Seeds 0-2 of the demo itself; each run's return read at the label count that both rules
    reached in every seed (203). Measured there when the demo was set: kcenter 98.2, sliced 97.6,
    dadagger 96.7, random 87.6; the bar, 5 above random, sits below each rule's margin."""
    demo.run_demo(tmp_path, workers=2, seeds=[0, 1, 2], echo=print)
    _, runs = read_sweep_dir(tmp_path)
    by_rule = {c.config["method"]: c.runs for c in configurations(runs)}
    assert {len(r) for r in by_rule.values()} == {3}
    mine, random = by_rule[RECOMMENDED], by_rule["random"]
    equal = min(r["metrics"][-1]["cumulative_queries"] for r in (*mine, *random))
    at = {
        name: np.mean([value_at(*return_curve(r), equal) for r in group])
        for name, group in (("mine", mine), ("random", random))
    }
    assert at["mine"] >= at["random"] + 5, (equal, at)


def test_the_demo_reading_quotes_what_its_committed_command_prints(capsys):
    """results/demo/README.md's paired figures are paired.py's output on the committed CSVs."""
    import runpy
    from pathlib import Path

    folder = Path(__file__).parents[1] / "results" / "demo"
    runpy.run_path(str(folder / "paired.py"), run_name="not main")["main"](
        folder / "curves.csv", folder / "runs.csv"
    )
    printed = capsys.readouterr().out
    reading = (folder / "README.md").read_text()
    quoted = ["+15.4 ± 5.3", "+13.9 ± 4.5", "+10.6 ± 4.1", "-1.5 ± 1.5", "-4.9 ± 2.6"]
    quoted += ["-10.7 ± 3.1", "-9.5 ± 5.8", "+8.2 ± 3.0", "+11.9 ± 5.5", "+16.6 ± 6.6"]
    quoted += ["97.6 ± 1.1", "82.2 ± 5.4", "149.0 ± 5.4", "1,028.1 ± 181.6", "-3.3 ± 12.1"]
    for figure in quoted:
        assert figure in printed, figure
        short = figure.replace("149.0 ± 5.4", "149 ± 5").replace("1,028.1 ± 181.6", "1,028 ± 182")
        assert short in reading, short
