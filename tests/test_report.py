"""The report: pure table functions on hand-made runs, and the files of a real small sweep."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dadagger.cli import app
from dadagger.config import RunConfig
from dadagger.data import DatasetStore
from dadagger.experiments.figures import histogram_panels, histogram_runs, read_labels
from dadagger.experiments.paper import PAPER_TABLE1, car_racing_claim, half_cheetah_claim, table1
from dadagger.experiments.report import (
    curves,
    parse_metrics,
    phase_times,
    read_sweep_dir,
    summarise,
    write_report,
)
from dadagger.experiments.sweep import load_sweep, parse_sweep, run_sweep
from dadagger.rundir import METRIC_COLUMNS


CAR = "dadagger/CarRacing-v0"


def _run(name: str, method: str, alpha: float, members: int, finals: list[tuple], *,
         env: str = "dadagger/PointMass-v0", eval_episodes: int = 4, iterations: int = 1,
         **config_keys) -> dict:
    """A finished run record; ``finals`` = (return, success rate, cumulative queries) per iteration."""
    config = RunConfig(env=env, method=method, alpha=alpha, members=members, seed=int(name[-1]),
                       iterations=iterations, eval_episodes=eval_episodes, **config_keys).to_dict()
    metrics = [{"iteration": i, "eval_return_mean": r, "eval_success_rate": s, "cumulative_queries": q,
                "queries": q - (finals[i - 1][2] if i else 0)} for i, (r, s, q) in enumerate(finals)]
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
    assert ours["loop_queries_mean"] == pytest.approx(25.0)  # (15 + 35) / 2: the start set left out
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
    assert rows["M=10"][0.1] == {"ours": None, "ours_std": None, "seeds": 0, "queries": None,
                                 "test": None, "test_std": None, "test_se": None, "paper": 0}
    assert rows["Random"][0.1]["ours"] == 0.0 and rows["DAgger"][1.0]["ours"] == 100.0


def test_test_success_pools_the_test_episodes_of_the_seeds_that_have_them():
    runs = [_run(f"dagger-s{s}", "dagger", 1.0, 1, [(1.0, 1.0, 3)], env=CAR) for s in range(3)]
    for run, rate in zip(runs[:2], [0.25, 0.75]):
        run["test"] = {"return_mean": 100 * rate, "success_rate": rate, "returns": [0.0] * 4}
    (row,) = summarise(runs)
    assert row["test_seeds"] == 2 and row["test_success_pct"] == pytest.approx(50.0)
    assert row["test_success_std_pct"] == pytest.approx(100 * math.sqrt(0.25 / 8))  # 8 episodes
    assert row["test_return_mean"] == pytest.approx(50.0) and row["test_return_std"] == pytest.approx(25.0)
    assert table1(summarise(runs))["rows"][-1]["cells"][1.0]["test"] == pytest.approx(50.0)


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
    claim = md.split("## Does the paper's claim hold?")[1]
    assert "- α=0.4: ours M=10 100 ± 0 (n=1), M=25 not run, random not run" in claim
    assert "then `dadagger report" in md


def test_report_of_a_small_sweep_matches_its_metrics(tmp_path):
    smoke = load_sweep("smoke")
    grid = [{"method": ["dadagger"], "members": [5], "alpha": [0.5]}, {"method": ["dagger"]}]
    sweep = parse_sweep({"base": {**smoke.base, "oneshot": True}, "grid": grid,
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
    shots = [json.loads((tmp_path / "runs" / n / "oneshot.json").read_text()) for n in finals]
    assert float(row["oneshot_dataset_size"]) == pytest.approx(mean(shots[:3], "dataset_size"))
    assert float(row["oneshot_return_mean"]) == pytest.approx(mean(shots[:3], "eval_return_mean"),
                                                              rel=1e-5)
    seconds = sum(sum(r[k] for r in parse_metrics((tmp_path / "runs" / n / "metrics.csv")
                                                  .read_text()) for k in r if k.endswith("_seconds"))
                  for n in finals) + sum(s["seconds"] for s in shots)
    md = (tmp_path / "report.md").read_text()
    assert f"Total compute of the sweep: {seconds / 3600:.3g} h" in md and "over all 5 runs" in md
    assert "## One-shot" in md and "Steering labels" not in md  # PointMass actions are 2-D
    assert "dadagger sweep mini.yaml --out" in md and "- dagger-s2: not started" in md
    assert "Runs: 5 of 6 finished" in md and "| dadagger | 3 |" in md
    meta, runs = read_sweep_dir(tmp_path)
    assert meta["report"]["expert_return"] == -1.0 and len(runs) == 6


def _with_dataset(root: Path, run: dict, actions: list[float], n_initial: int) -> dict:
    """Write ``run`` and a dataset.h5 of 1-D labels, the first ``n_initial`` from iteration 0."""
    _write_run(root, run)
    n = len(actions)
    DatasetStore(root / "runs" / run["name"] / "dataset.h5").append(
        obs=np.zeros((n, 2), np.float32), action=np.array(actions, np.float32).reshape(n, 1),
        iteration=np.array([0] * n_initial + [1] * (n - n_initial), np.int32), score=np.zeros(n),
        source=np.array([0] * n_initial + [1] * (n - n_initial), np.uint8))
    return {**run, "path": str(root / "runs" / run["name"])}


def test_label_histograms_pool_seeds_and_skip_missing_datasets(tmp_path):
    finals = [(0, 0.0, 4), (800.0, 1.0, 6)]
    runs = [_with_dataset(tmp_path, _run("dagger-s0", "dagger", 1.0, 1, finals, env=CAR),
                          [0.0, 0.05, -0.5, 0.95, -1.0, 0.3], n_initial=4),
            _with_dataset(tmp_path, _run("dagger-s1", "dagger", 1.0, 1, finals, env=CAR),
                          [0.0, 0.0, 0.5, 0.5], n_initial=3),
            _with_dataset(tmp_path, _run("dadagger-M10-a0.4-s0", "dadagger", 0.4, 10, finals,
                                         env=CAR), [0.2] * 5, n_initial=4),
            _with_dataset(tmp_path, _run("dadagger-M25-a0.4-s0", "dadagger", 0.4, 25, finals,
                                         env=CAR), [0.2] * 5, n_initial=4)]
    lost = _run("dadagger-M10-a0.1-s0", "dadagger", 0.1, 10, finals, env=CAR)
    _write_run(tmp_path, lost)  # finished, but its dataset.h5 is gone
    runs.append({**lost, "path": str(tmp_path / "runs" / lost["name"])})
    names = histogram_runs(runs)
    assert "dadagger-M25-a0.4-s0" not in names  # the paper shows M=10 only
    labels, missing = read_labels(runs, names)
    assert missing == ["dadagger-M10-a0.1-s0: no dataset.h5"]
    initial, dagger, ours = histogram_panels(runs, labels)
    assert initial["title"] == "initial set (dagger-s0)" and sum(initial["counts"]) == 4
    assert initial["near_straight"] == 0.5 and initial["counts"][5] == 1  # -0.5: [-0.5, -0.4)
    assert initial["counts"][19] == 1 and initial["counts"][10] == 2  # 0.95; 0.0 and 0.05
    assert dagger["title"] == "DAgger" and dagger["seeds"] == 2 and dagger["size_per_seed"] == 5
    assert dagger["near_straight"] == pytest.approx(4 / 10) and sum(dagger["counts"]) == 10
    assert dagger["counts"][0] == 1 and dagger["counts"][19] == 1  # -1.0 and 0.95: the end bins
    assert ours["title"] == "DADAgger M=10 α=0.4" and ours["near_straight"] == 0.0
    assert ours["counts"][12] == 5  # 0.2 falls in [0.2, 0.3)
    written = write_report(tmp_path)
    assert tmp_path / "label_histograms.png" in written
    md = (tmp_path / "report.md").read_text()
    assert "![label_histograms.png](label_histograms.png)" in md
    assert "| DAgger | 2 | 5 | 40.0 |" in md and "- dadagger-M10-a0.1-s0: no dataset.h5" in md


def test_empty_start_panel_and_no_histogram_for_wider_actions(tmp_path):
    empty = _run("dadagger-s0", "dadagger", 0.1, 10, [(0, 0.0, 0), (1, 0.0, 3)], env=CAR,
                 initial_episodes=0)
    run = _with_dataset(tmp_path, empty, [0.5, -0.5, 0.0], n_initial=0)
    (panel,) = histogram_panels([run], read_labels([run], histogram_runs([run]))[0])
    assert panel["title"] == "empty start: DADAgger M=10 α=0.1" and panel["size_per_seed"] == 3
    wide = {**_run("dagger-s0", "dagger", 1.0, 1, [(0, 0.0, 2)]),
            "path": str(tmp_path / "wide")}
    Path(wide["path"]).mkdir()
    DatasetStore(Path(wide["path"]) / "dataset.h5").append(
        obs=np.zeros((2, 2)), action=np.zeros((2, 2)), iteration=np.zeros(2, np.int32),
        score=np.zeros(2), source=np.zeros(2, np.uint8))
    assert read_labels([wide], ["dagger-s0"]) is None  # 2-D actions: not steering


def _shot(size: int, ret: float, rate: float | None) -> dict:
    return {"dataset_size": size, "eval_return_mean": ret, "eval_success_rate": rate,
            "eval_return_std": 0.0, "eval_returns": [ret], "seconds": 30.0}


def test_oneshot_numbers_and_the_empty_start_claim(tmp_path):
    finals = [(0, 0.0, 0), (10.0, 0.0, 50)]
    for seed, shot in enumerate([_shot(700, 900.0, 1.0), _shot(800, 500.0, 2 / 3), None]):
        run = _run(f"dadagger-s{seed}", "dadagger", 0.1, 10, finals, env=CAR, initial_episodes=0,
                   oneshot=True)
        _write_run(tmp_path, run)
        if shot:
            (tmp_path / "runs" / run["name"] / "oneshot.json").write_text(json.dumps(shot))
    write_report(tmp_path)
    with open(tmp_path / "summary.csv") as fh:
        (row,) = csv.DictReader(fh)
    assert row["oneshot_dataset_size"] == "750" and row["oneshot_return_mean"] == "700"
    assert row["oneshot_success_pct"] == "50"  # one of two seeds succeeded on every episode
    md = (tmp_path / "report.md").read_text()
    assert "| dadagger | 2 | 750 | 50 ± 35 | 700.0 ± 200.0 |" in md
    assert "Finished but without oneshot.json yet: dadagger-s2." in md
    assert "746 samples" in md and "completed all its evaluation laps in 1 of 2 seeds" in md
    assert "## Car Racing: lap success" not in md  # an empty start is not Table 1's experiment
    assert "| fit | eval | oneshot | total |" in md  # the refit's time is counted


def test_configs_saved_before_a_key_existed_group_with_new_ones(tmp_path):
    for seed in (0, 1):
        run = _run(f"dagger-s{seed}", "dagger", 1.0, 1, [(0, None, 1), (1.0, None, 2)])
        if seed == 0:
            del run["config"]["oneshot"]  # written by an older version
        _write_run(tmp_path, run)
    _, runs = read_sweep_dir(tmp_path)
    (row,) = summarise(runs)
    assert row["seeds"] == 2


def test_phase_times_sum_iterations_and_the_sweep(tmp_path):
    runs = [_run(f"dagger-s{s}", "dagger", 1.0, 1, [(0, None, 1), (1, None, 2)]) for s in (0, 1)]
    runs.append({**_run("dagger-s2", "dagger", 1.0, 1, [(0, None, 1)]), "status": "partial"})
    for run, k in zip(runs, (1, 2, 3)):
        for row in run["metrics"]:
            row |= {"rollout_seconds": 10.0 * k, "fit_seconds": 100.0 * k, "eval_seconds": None}
    (row,) = phase_times(runs)["rows"]
    assert row["runs"] == 2 and row["rollout"] == 30.0 and row["fit"] == 300.0
    assert row["eval"] == 0.0 and row["total"] == 330.0
    assert phase_times(runs)["sweep_hours"] == pytest.approx((220 + 440 + 330) / 3600)


def test_half_cheetah_claim_is_computed_from_the_summary(tmp_path):
    cheetah = "HalfCheetah-v5"

    def final(name: str, method: str, alpha: float, members: int, ret: float, queries: int):
        return _run(name, method, alpha, members, [(0, None, 1000), (ret, None, queries)],
                    env=cheetah)

    runs = [final(f"dagger-s{s}", "dagger", 1.0, 1, r, 20000)
            for s, r in enumerate([4000.0, 5000.0])]  # mean 4500, std 500: the bar is 4000
    runs += [final("dadagger-M10-a0.1-s0", "dadagger", 0.1, 10, 4100.0, 2000),
             final("dadagger-M25-a0.1-s0", "dadagger", 0.1, 25, 3000.0, 2000),
             final("random-a0.1-s0", "random", 0.1, 1, 4200.0, 2000)]
    lines = "\n".join(half_cheetah_claim(summarise(runs), expert_return=9000.0))
    assert "**dadagger-M10-a0.1**: final return 4,100 ± 0 (n=1) = 91.1% of DAgger's" in lines
    assert "with 10.0% of its queries" in lines and "4,100 ≥ 4,000: the claim **holds**" in lines
    assert "3,000 < 4,000: the claim **does not hold**" in lines
    assert "(**random-a0.1**)" in lines and "it **does** reach DAgger's return" in lines
    assert "do not show that choosing by disagreement matters" in lines
    assert "none reaches it" in lines
    alone = "\n".join(half_cheetah_claim(summarise(runs[:2])))
    assert "No finished DADAgger configuration at α=0.1" in alone
    for run in runs[:3]:
        _write_run(tmp_path, run)
    write_report(tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert "Random querying at α=0.1 did not finish: whether disagreement matters" in md


def test_car_racing_claim_compares_with_random_beside_the_paper():
    runs = [_run(f"dadagger-M10-a0.1-s{s}", "dadagger", 0.1, 10, [(1.0, ok, 10)], env=CAR)
            for s, ok in enumerate([1.0, 0.0])]
    runs += [_run("random-a0.1-s0", "random", 0.1, 1, [(1.0, 0.0, 10)], env=CAR)]
    bullets = {line[:8]: line for line in car_racing_claim(table1(summarise(runs)))}
    assert bullets["- α=0.1:"].startswith(
        "- α=0.1: ours M=10 50 ± 35 (n=2), M=25 not run, random 0 ± 0 (n=1); "
        "paper M=10 0, M=25 60, Random 40.")
    assert "M=10 is above random (paper: below; differs); M=25 not run." in bullets["- α=0.1:"]
    assert "Random querying at this α did not finish" in bullets["- α=0.2:"]


def test_test_track_claim_counts_seed_level_differences_only():
    def runs(method, alpha, members, rates):
        out = [_run(f"{method}-s{s}", method, alpha, members, [(1.0, 1.0, 3)], env=CAR) for s in range(len(rates))]
        for run, rate in zip(out, rates):
            run["test"] = {"return_mean": rate, "success_rate": rate, "returns": [0.0] * 20}
        return out

    summary = summarise(runs("dadagger", 0.1, 10, [1.0, 1.0, 0.9]) + runs("random", 0.1, 1, [0.0, 0.1, 0.0])
                        + runs("dagger", 1.0, 1, [1.0, 1.0, 1.0]))
    (row,) = [r for r in summary if r["method"] == "random"]
    assert row["test_success_se_pct"] == pytest.approx(100 * np.std([0, 0.1, 0], ddof=1) / math.sqrt(3))
    text = "\n".join(car_racing_claim(table1(summary)))
    assert "DAgger: 100 ± 0% with 3 queries" in text
    assert "M=10 97 ± 2% (3 queries; above random, indistinguishable from DAgger)" in text


def test_test_success_figure_is_drawn_only_where_runs_were_tested(tmp_path):
    from dadagger.experiments.figures import plot_test_success

    runs = [_run("dagger-s0", "dagger", 1.0, 1, [(1.0, 1.0, 3)], env=CAR)]
    assert not plot_test_success(summarise(runs), tmp_path / "none.png") and not (tmp_path / "none.png").exists()
    runs[0]["test"] = {"return_mean": 1.0, "success_rate": 0.5, "returns": [0.0] * 2}
    assert plot_test_success(summarise(runs), tmp_path / "t.png")
    assert (tmp_path / "t.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
