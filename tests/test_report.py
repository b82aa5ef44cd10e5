"""The report: pure table functions on hand-made runs, and the files of a real small sweep."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dadagger.cli import app
from dadagger.config import RunConfig
from dadagger.experiments.report import (
    PAPER_TABLE1,
    curves,
    parse_metrics,
    read_sweep_dir,
    summarise,
    table1,
    write_report,
)
from dadagger.experiments.sweep import load_sweep, parse_sweep, run_sweep
from dadagger.rundir import METRIC_COLUMNS


def _run(name: str, method: str, alpha: float, members: int, finals: list[tuple], *,
         env: str = "dadagger/PointMass-v0", eval_episodes: int = 4, iterations: int = 1) -> dict:
    """A finished run record; ``finals`` = (return, success rate, cumulative queries) per iteration."""
    config = RunConfig(env=env, method=method, alpha=alpha, members=members, seed=int(name[-1]),
                       iterations=iterations, eval_episodes=eval_episodes).to_dict()
    metrics = [{"iteration": i, "eval_return_mean": r, "eval_success_rate": s, "cumulative_queries": q}
               for i, (r, s, q) in enumerate(finals)]
    return {"name": name, "config": config, "metrics": metrics, "status": "finished", "detail": ""}


def test_summary_aggregates_final_iterations_over_seeds():
    runs = [_run("dadagger-a0.1-s0", "dadagger", 0.1, 10, [(0.0, 0.0, 5), (10.0, 1.0, 20)]),
            _run("dadagger-a0.1-s1", "dadagger", 0.1, 10, [(0.0, 0.0, 5), (20.0, 0.5, 40)]),
            _run("dagger-s0", "dagger", 1.0, 1, [(0.0, 0.0, 5), (30.0, 1.0, 100)]),
            {**_run("dagger-s1", "dagger", 1.0, 1, [(0.0, 0.0, 5)]), "status": "partial"}]
    ours, dagger = summarise(runs, expert_return=60.0)
    assert ours["configuration"] == "dadagger-a0.1" and ours["seeds"] == 2 and dagger["seeds"] == 1
    assert ours["final_return_mean"] == 15.0 and ours["final_return_std"] == 5.0
    assert ours["success_pct"] == 75.0
    assert ours["success_std_pct"] == pytest.approx(100 * math.sqrt(0.75 * 0.25 / 8))  # 2 seeds x 4 episodes
    assert ours["lap_success_pct"] == 50.0  # one seed of two succeeded on every episode
    assert ours["lap_success_std_pct"] == pytest.approx(100 * math.sqrt(0.25 / 2))
    assert ours["queries_mean"] == 30.0
    assert ours["pct_of_dagger_return"] == pytest.approx(50.0)
    assert ours["pct_of_dagger_queries"] == pytest.approx(30.0)
    assert ours["pct_of_expert_return"] == pytest.approx(25.0)
    (curve,) = [c for c in curves(runs) if c["method"] == "dadagger"]
    assert curve["iteration"] == [0, 1] and curve["return_mean"] == [0.0, 15.0]
    assert curve["queries"] == [5.0, 30.0] and curve["success_mean"] == [0.0, 75.0]


def test_success_is_empty_where_the_env_defines_none():
    (row,) = summarise([_run("dagger-s0", "dagger", 1.0, 1, [(1.0, None, 3)])])
    assert row["success_pct"] is None and row["lap_success_pct"] is None
    assert row["pct_of_dagger_return"] == 100.0 and row["pct_of_expert_return"] is None


def test_table1_puts_the_papers_numbers_beside_ours():
    car = "dadagger/CarRacing-v0"
    runs = [_run(f"dadagger-M25-a0.2-s{s}", "dadagger", 0.2, 25, [(900.0, ok, 500)], env=car)
            for s, ok in enumerate([1.0, 1.0, 0.5])]
    runs += [_run("random-a0.1-s0", "random", 0.1, 1, [(100.0, 0.0, 300)], env=car),
             _run("dagger-s0", "dagger", 1.0, 1, [(950.0, 1.0, 4000)], env=car)]
    table = table1(summarise(runs))
    assert table["alphas"] == [0.1, 0.2, 0.4]
    rows = {r["label"]: r["cells"] for r in table["rows"]}
    assert list(rows) == ["M=10", "M=25", "Random", "DAgger"]
    cell = rows["M=25"][0.2]
    assert cell["ours"] == pytest.approx(200 / 3) and cell["seeds"] == 3 and cell["queries"] == 500
    assert cell["ours_std"] == pytest.approx(100 * math.sqrt(2 / 9 / 3))
    assert cell["paper"] == PAPER_TABLE1["M=25"][0.2] == 100
    assert rows["M=10"][0.1] == {"ours": None, "ours_std": None, "seeds": 0, "queries": None, "paper": 0}
    assert rows["Random"][0.1]["ours"] == 0.0 and rows["DAgger"][1.0]["ours"] == 100.0


def _write_run(root: Path, run: dict) -> None:
    path = root / "runs" / run["name"]
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps(run["config"]))
    with open(path / "metrics.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=METRIC_COLUMNS)
        writer.writeheader()
        writer.writerows({k: "" if v is None else v for k, v in row.items()} for row in run["metrics"])


def test_car_racing_report_has_table1_and_lists_what_is_missing(tmp_path):
    car = "dadagger/CarRacing-v0"
    finals = [(0, 0.0, 9), (800.0, 1.0, 99)]
    _write_run(tmp_path, _run("dadagger-M10-a0.4-s0", "dadagger", 0.4, 10, finals, env=car))
    _write_run(tmp_path, _run("dagger-s0", "dagger", 1.0, 1, [(0, 0.0, 9)], env=car))  # 1 of 2 iterations
    (tmp_path / "runs" / "empty").mkdir()  # no config.json: not a run
    written = write_report(tmp_path, expert_return=900.0)
    assert {p.name for p in written} == {"report.md", "summary.csv", "return.png", "success.png"}
    md = (tmp_path / "report.md").read_text()
    assert "the paper's Table 1" in md and "100 ± 0 (n=1); paper 100 ± 20; 99 queries" in md
    assert "- dagger-s0: partial (1 of 2 iterations)" in md
    assert "then `dadagger report" in md


def test_report_of_a_small_sweep_matches_its_metrics(tmp_path):
    smoke = load_sweep("smoke")
    grid = [{"method": ["dadagger"], "members": [5], "alpha": [0.5]}, {"method": ["dagger"]}]
    sweep = parse_sweep({"base": smoke.base, "grid": grid,
                         "seeds": [0, 1, 2], "report": {"expert_return": -1.0}}, source="mini.yaml")
    outcome = run_sweep(sweep, tmp_path, workers=2, progress=False, log=lambda _: None)
    assert len(outcome.finished) == 6
    shutil.rmtree(tmp_path / "runs" / "dagger-s2")  # one run lost: the report must say so
    result = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert result.exit_code == 0, result.output
    for name in ("report.md", "summary.csv", "return.png", "success.png"):
        assert (tmp_path / name).stat().st_size > 0
    with open(tmp_path / "summary.csv") as fh:
        summary = {row["configuration"]: row for row in csv.DictReader(fh)}
    assert set(summary) == {"dadagger", "dagger"}
    assert summary["dadagger"]["seeds"] == "3" and summary["dagger"]["seeds"] == "2"
    finals = {name: parse_metrics((tmp_path / "runs" / name / "metrics.csv").read_text())[-1]
              for name in ("dadagger-s0", "dadagger-s1", "dadagger-s2", "dagger-s0", "dagger-s1")}
    ours = [f for n, f in finals.items() if n.startswith("dadagger")]
    daggers = [f for n, f in finals.items() if n.startswith("dagger")]
    mean = lambda rows, key: sum(r[key] for r in rows) / len(rows)  # noqa: E731
    row = summary["dadagger"]
    assert float(row["final_return_mean"]) == pytest.approx(mean(ours, "eval_return_mean"), rel=1e-5)
    assert float(row["queries_mean"]) == pytest.approx(mean(ours, "cumulative_queries"), rel=1e-5)
    assert float(row["success_pct"]) == pytest.approx(100 * mean(ours, "eval_success_rate"), rel=1e-5)
    assert float(row["pct_of_dagger_queries"]) == pytest.approx(
        100 * mean(ours, "cumulative_queries") / mean(daggers, "cumulative_queries"), rel=1e-5)
    assert float(row["pct_of_expert_return"]) == pytest.approx(
        -100 * mean(ours, "eval_return_mean"), rel=1e-5)
    md = (tmp_path / "report.md").read_text()
    assert "dadagger sweep mini.yaml --out" in md and "- dagger-s2: not started" in md
    assert "Runs: 5 of 6 finished" in md and "| dadagger | 3 |" in md
    meta, runs = read_sweep_dir(tmp_path)
    assert meta["report"]["expert_return"] == -1.0 and len(runs) == 6
