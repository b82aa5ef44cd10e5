"""The report: pure table functions on hand-made runs, and the files of a real small sweep."""

from __future__ import annotations

import ast
import csv
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dadagger.config import RunConfig
from dadagger.errors import UserError
from dadagger.experiments import efficiency, records, stats
from dadagger.experiments.figures import _marker, histogram_panels, histogram_runs, read_labels
from dadagger.experiments.paper import PAPER_TABLE1, car_racing_claim, half_cheetah_claim, table1
from dadagger.experiments.records import parse_metrics, read_sweep_dir
from dadagger.experiments.report import (
    curves,
    per_env,
    phase_times,
    summarise,
    write_report,
)
from dadagger.experiments.sweep import load_sweep, parse_sweep, run_sweep
from dadagger.interfaces.cli import app
from dadagger.storage.data import DatasetStore
from dadagger.storage.rundir import METRIC_COLUMNS

CAR = "dadagger/CarRacing-v0"


def _run(
    name: str,
    method: str,
    alpha: float,
    members: int,
    finals: list[tuple],
    *,
    env: str = "dadagger/PointMass-v0",
    eval_episodes: int = 4,
    iterations: int = 1,
    **config_keys,
) -> dict:
    """A finished run record; ``finals`` = (return, success rate, cumulative queries) per
    iteration."""
    config = RunConfig(
        env=env,
        method=method,
        alpha=alpha,
        members=members,
        seed=int(name[-1]),
        iterations=iterations,
        eval_episodes=eval_episodes,
        **config_keys,
    ).to_dict()
    metrics = [
        {
            "iteration": i,
            "eval_return_mean": r,
            "eval_success_rate": s,
            "cumulative_queries": q,
            "queries": q - (finals[i - 1][2] if i else 0),
        }
        for i, (r, s, q) in enumerate(finals)
    ]
    return {"name": name, "config": config, "metrics": metrics, "status": "finished", "detail": ""}


def test_summary_aggregates_final_iterations_over_seeds():
    runs = [
        _run("dadagger-a0.1-s0", "dadagger", 0.1, 10, [(0.0, 0.0, 5), (10.0, 1.0, 20)]),
        _run("dadagger-a0.1-s1", "dadagger", 0.1, 10, [(0.0, 0.0, 5), (20.0, 0.5, 40)]),
        _run("dagger-s0", "dagger", 1.0, 1, [(0.0, 0.0, 5), (30.0, 1.0, 100)]),
        {**_run("dagger-s1", "dagger", 1.0, 1, [(0.0, 0.0, 5)]), "status": "partial"},
    ]
    ours, dagger = summarise(runs, expert_return=60.0)
    assert ours["configuration"] == "dadagger-a0.1" and ours["seeds"] == 2 and dagger["seeds"] == 1
    assert ours["final_return_mean"] == 15.0 and ours["final_return_std"] == 5.0
    assert ours["success_pct"] == 75.0
    assert ours["success_binomial_pct"] == pytest.approx(
        100 * math.sqrt(0.75 * 0.25 / 8)
    )  # 2 seeds x 4 episodes
    assert ours["success_se_pct"] == pytest.approx(25.0)  # rates 1.0 and 0.5: sample std / sqrt(2)
    assert ours["final_return_se"] == pytest.approx(5.0) and ours["recommended"] is False
    assert ours["lap_success_pct"] == 50.0  # one seed of two succeeded on every episode
    assert ours["lap_success_se_pct"] == pytest.approx(50.0)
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
    runs = [
        _run(f"dadagger-M25-a0.2-s{s}", "dadagger", 0.2, 25, [(900.0, ok, 500)], env=car)
        for s, ok in enumerate([1.0, 1.0, 0.5])
    ]
    runs += [
        _run("random-a0.1-s0", "random", 0.1, 1, [(100.0, 0.0, 300)], env=car),
        _run("dagger-s0", "dagger", 1.0, 1, [(950.0, 1.0, 4000)], env=car),
    ]
    table = table1(summarise(runs))
    assert table["alphas"] == [0.1, 0.2, 0.4]
    rows = {r["label"]: r["cells"] for r in table["rows"]}
    assert list(rows) == ["M=10", "M=25", "Random", "DAgger"]
    cell = rows["M=25"][0.2]
    assert cell["ours"] == pytest.approx(200 / 3) and cell["seeds"] == 3 and cell["queries"] == 500
    assert cell["ours_se"] == pytest.approx(np.std([100, 100, 0], ddof=1) / math.sqrt(3))
    assert cell["paper"] == PAPER_TABLE1["M=25"][0.2] == 100
    assert rows["M=10"][0.1]["ours"] is None and rows["M=10"][0.1]["seeds"] == 0
    assert rows["M=10"][0.1]["paper"] == 0
    assert rows["Random"][0.1]["ours"] == 0.0 and rows["DAgger"][1.0]["ours"] == 100.0


def test_test_success_pools_the_test_episodes_of_the_seeds_that_have_them():
    runs = [_run(f"dagger-s{s}", "dagger", 1.0, 1, [(1.0, 1.0, 3)], env=CAR) for s in range(3)]
    for run, rate in zip(runs[:2], [0.25, 0.75], strict=True):
        run["test"] = {"return_mean": 100 * rate, "success_rate": rate, "returns": [0.0] * 4}
    (row,) = summarise(runs)
    assert row["test_seeds"] == 2 and row["test_success_pct"] == pytest.approx(50.0)
    assert row["test_success_binomial_pct"] == pytest.approx(
        100 * math.sqrt(0.25 / 8)
    )  # 8 episodes
    assert row["test_success_se_pct"] == pytest.approx(25.0)  # the seeds' rates 0.25 and 0.75
    assert row["test_return_mean"] == pytest.approx(50.0) and row[
        "test_return_std"
    ] == pytest.approx(25.0)
    assert table1(summarise(runs))["rows"][-1]["cells"][1.0]["test"] == pytest.approx(50.0)


def _write_run(root: Path, run: dict) -> None:
    path = root / "runs" / run["name"]
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps(run["config"]))
    with open(path / "metrics.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=METRIC_COLUMNS)
        writer.writeheader()
        writer.writerows(
            {k: "" if v is None else v for k, v in row.items()} for row in run["metrics"]
        )


def test_car_racing_report_has_table1_and_lists_what_is_missing(tmp_path):
    car = "dadagger/CarRacing-v0"
    finals = [(0, 0.0, 9), (800.0, 1.0, 99)]
    _write_run(tmp_path, _run("dadagger-M10-a0.4-s0", "dadagger", 0.4, 10, finals, env=car))
    _write_run(
        tmp_path, _run("dagger-s0", "dagger", 1.0, 1, [(0, 0.0, 9)], env=car)
    )  # 1 of 2 iterations
    (tmp_path / "runs" / "empty").mkdir()  # no config.json: not a run
    written = write_report(tmp_path, expert_return=900.0)
    assert {p.name for p in written} == {
        "report.md",
        "summary.csv",
        "runs.csv",
        "curves.csv",
        "return.png",
        "success.png",
        "label_efficiency.png",
    }
    md = (tmp_path / "report.md").read_text()
    assert "the paper's Table 1" in md and "100 (n=1); paper 100 ± 20; 99 queries" in md
    _assert_tables_name_their_plus_minus(md)
    assert "- dagger-s0: partial (1 of 2 iterations)" in md
    claim = md.split("## Does the paper's claim hold?")[1]
    assert "- α=0.4: ours M=10 100 (n=1), M=25 not run, random not run" in claim
    assert "then `dadagger report" in md


def test_report_of_a_small_sweep_matches_its_metrics(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the sweep directory given as a relative path, as a user types it
    smoke = load_sweep("smoke")
    grid = [{"method": ["dadagger"], "members": [5], "alpha": [0.5]}, {"method": ["dagger"]}]
    sweep = parse_sweep(
        {
            "base": {**smoke.base, "oneshot": True},
            "grid": grid,
            "seeds": [0, 1, 2],
            "report": {"expert_return": -1.0},
        },
        source="mini.yaml",
    )
    outcome = run_sweep(sweep, "sw", workers=2, progress=False, log=lambda _: None)
    assert len(outcome.finished) == 6
    shutil.rmtree(tmp_path / "sw" / "runs" / "dagger-s2")  # one run lost: the report must say so
    result = CliRunner().invoke(app, ["report", "sw"])
    assert result.exit_code == 0, result.output
    out = tmp_path / "sw"
    for name in ("report.md", "summary.csv", "runs.csv", "return.png", "success.png"):
        assert (out / name).stat().st_size > 0
    for name in ("report.md", "summary.csv", "runs.csv", "sweep.yaml"):  # no machine's path
        content = (out / name).read_text()
        assert str(tmp_path) not in content and not re.search(
            r"(?<![\w.])/(root|home|work|tmp)/", content
        )
    assert "command: dadagger sweep mini.yaml --out sw\n" in (out / "sweep.yaml").read_text()
    with open(out / "summary.csv") as fh:
        summary = {row["configuration"]: row for row in csv.DictReader(fh)}
    assert set(summary) == {"dadagger", "dagger"}
    assert summary["dadagger"]["seeds"] == "3" and summary["dagger"]["seeds"] == "2"
    names = ("dadagger-s0", "dadagger-s1", "dadagger-s2", "dagger-s0", "dagger-s1")
    metrics = {n: parse_metrics((out / "runs" / n / "metrics.csv").read_text()) for n in names}
    finals = {n: m[-1] for n, m in metrics.items()}
    ours = [f for n, f in finals.items() if n.startswith("dadagger")]
    daggers = [f for n, f in finals.items() if n.startswith("dagger")]

    def mean(rows, key):
        return sum(r[key] for r in rows) / len(rows)

    row = summary["dadagger"]
    assert float(row["final_return_mean"]) == pytest.approx(
        mean(ours, "eval_return_mean"), rel=1e-5
    )
    assert float(row["final_return_se"]) == pytest.approx(
        np.std([f["eval_return_mean"] for f in ours], ddof=1) / math.sqrt(3), rel=1e-5
    )
    assert float(row["queries_mean"]) == pytest.approx(mean(ours, "cumulative_queries"), rel=1e-5)
    assert float(row["success_pct"]) == pytest.approx(
        100 * mean(ours, "eval_success_rate"), rel=1e-5
    )
    assert float(row["pct_of_dagger_queries"]) == pytest.approx(
        100 * mean(ours, "cumulative_queries") / mean(daggers, "cumulative_queries"), rel=1e-5
    )
    assert float(row["pct_of_expert_return"]) == pytest.approx(
        -100 * mean(ours, "eval_return_mean"), rel=1e-5
    )
    assert row["auc_norm"] == "" and row["labels_to_80pct_expert_seeds"] == "0"  # expert return < 0
    shots = [json.loads((out / "runs" / n / "oneshot.json").read_text()) for n in finals]
    assert float(row["oneshot_dataset_size"]) == pytest.approx(mean(shots[:3], "dataset_size"))
    assert float(row["oneshot_return_mean"]) == pytest.approx(
        mean(shots[:3], "eval_return_mean"), rel=1e-5
    )
    with open(out / "runs.csv") as fh:
        per_run = {r["name"]: r for r in csv.DictReader(fh)}
    assert set(per_run) == {*names, "dagger-s2"} and per_run["dagger-s2"]["status"] == "not started"
    for n in names:  # each run's own figures, from which the summary is recomputed
        r, m = per_run[n], metrics[n]
        assert r["status"] == "finished" and int(r["seed"]) == int(n[-1])
        assert float(r["final_return"]) == pytest.approx(m[-1]["eval_return_mean"], rel=1e-5)
        assert (
            int(r["queries"]) == m[-1]["cumulative_queries"]
            and int(r["start_labels"]) == m[0]["queries"]
        )
        assert int(r["dataset_size"]) == m[-1]["dataset_size"]
        assert float(r["rollout_states_mean"]) == pytest.approx(
            np.mean([x["visited_states"] for x in m[1:]])
        )
        assert float(r["final_episode_length"]) == pytest.approx(m[-1]["eval_episode_length"])
    assert {"alpha", "members"} <= set(per_run["dagger-s0"])  # the keys the sweep varies
    assert "eval_episodes" not in per_run["dagger-s0"]  # one value in the whole sweep
    seconds = sum(float(r["total_seconds"]) for r in per_run.values() if r["total_seconds"])
    md = (out / "report.md").read_text()
    assert f"Total compute of the sweep: {seconds / 3600:.3g} h" in md and "over all 5 runs" in md
    assert seconds == pytest.approx(
        sum(sum(x[k] for x in m for k in x if k.endswith("_seconds")) for m in metrics.values())
        + sum(s["seconds"] for s in shots),
        rel=1e-5,  # each run's total_seconds is written to 6 significant digits
    )
    assert "## One-shot" in md and "Steering labels" not in md  # PointMass actions are 2-D
    assert "Produced by `dadagger sweep mini.yaml --out sw` then `dadagger report sw`" in md
    assert "- dagger-s2: not started" in md
    assert "Runs: 5 of 6 finished" in md and "| dadagger | 3 |" in md
    assert "## Label efficiency" not in md  # no positive expert return: no shares of it
    meta, runs = read_sweep_dir("sw")
    assert meta["report"]["expert_return"] == -1.0 and len(runs) == 6
    assert all(not Path(r["path"]).is_absolute() for r in runs)


def _with_dataset(root: Path, run: dict, actions: list[float], n_initial: int) -> dict:
    """Write ``run`` and a dataset.h5 of 1-D labels, the first ``n_initial`` from iteration 0."""
    _write_run(root, run)
    n = len(actions)
    DatasetStore(root / "runs" / run["name"] / "dataset.h5").append(
        obs=np.zeros((n, 2), np.float32),
        action=np.array(actions, np.float32).reshape(n, 1),
        iteration=np.array([0] * n_initial + [1] * (n - n_initial), np.int32),
        score=np.zeros(n),
        source=np.array([0] * n_initial + [1] * (n - n_initial), np.uint8),
    )
    return {**run, "path": str(root / "runs" / run["name"])}


def test_label_histograms_pool_seeds_and_skip_missing_datasets(tmp_path):
    finals = [(0, 0.0, 4), (800.0, 1.0, 6)]
    runs = [
        _with_dataset(
            tmp_path,
            _run("dagger-s0", "dagger", 1.0, 1, finals, env=CAR),
            [0.0, 0.05, -0.5, 0.95, -1.0, 0.3],
            n_initial=4,
        ),
        _with_dataset(
            tmp_path,
            _run("dagger-s1", "dagger", 1.0, 1, finals, env=CAR),
            [0.0, 0.0, 0.5, 0.5],
            n_initial=3,
        ),
        _with_dataset(
            tmp_path,
            _run("dadagger-M10-a0.4-s0", "dadagger", 0.4, 10, finals, env=CAR),
            [0.2] * 5,
            n_initial=4,
        ),
        _with_dataset(
            tmp_path,
            _run("dadagger-M25-a0.4-s0", "dadagger", 0.4, 25, finals, env=CAR),
            [0.2] * 5,
            n_initial=4,
        ),
    ]
    lost = _run("dadagger-M10-a0.1-s0", "dadagger", 0.1, 10, finals, env=CAR)
    _write_run(tmp_path, lost)  # finished, but its dataset.h5 is gone
    runs.append({**lost, "path": str(tmp_path / "runs" / lost["name"])})
    names = histogram_runs(runs)
    assert "dadagger-M25-a0.4-s0" not in names  # the paper shows M=10 only
    labels, missing = read_labels(runs, names)
    assert missing == ["dadagger-M10-a0.1-s0: no dataset"]
    initial, dagger, ours = histogram_panels(runs, labels)
    assert initial["title"] == "initial set (dagger-s0)" and sum(initial["counts"]) == 4
    assert initial["near_straight"] == 0.5 and initial["counts"][5] == 1  # -0.5: [-0.5, -0.4)
    assert initial["counts"][19] == 1 and initial["counts"][10] == 2  # 0.95; 0.0 and 0.05
    assert dagger["title"] == "dagger" and dagger["seeds"] == 2 and dagger["size_per_seed"] == 5
    assert dagger["near_straight"] == pytest.approx(4 / 10) and sum(dagger["counts"]) == 10
    assert dagger["counts"][0] == 1 and dagger["counts"][19] == 1  # -1.0 and 0.95: the end bins
    assert ours["title"] == "dadagger M=10 α=0.4" and ours["near_straight"] == 0.0
    assert ours["counts"][12] == 5  # 0.2 falls in [0.2, 0.3)
    written = write_report(tmp_path)
    assert tmp_path / "label_histograms.png" in written
    with open(tmp_path / "label_histograms.csv") as fh:  # the figure's numbers, without datasets
        rows = {r["configuration"]: r for r in csv.DictReader(fh)}
    assert [int(rows["dagger"][f"bin_{e:+.1f}"]) for e in dagger["edges"][:-1]] == dagger["counts"]
    assert float(rows["dagger"]["near_straight"]) == pytest.approx(0.4)
    assert rows["initial set"]["panel"] == "initial set (dagger-s0)"
    md = (tmp_path / "report.md").read_text()
    assert "![label_histograms.png](label_histograms.png)" in md
    assert "| dagger | 2 | 5 | 40.0 |" in md and "- dadagger-M10-a0.1-s0: no dataset" in md


def test_empty_start_panel_and_no_histogram_for_wider_actions(tmp_path):
    empty = _run(
        "dadagger-s0", "dadagger", 0.1, 10, [(0, 0.0, 0), (1, 0.0, 3)], env=CAR, initial_episodes=0
    )
    run = _with_dataset(tmp_path, empty, [0.5, -0.5, 0.0], n_initial=0)
    (panel,) = histogram_panels([run], read_labels([run], histogram_runs([run]))[0])
    assert panel["title"] == "empty start: dadagger M=10 α=0.1" and panel["size_per_seed"] == 3
    wide = {**_run("dagger-s0", "dagger", 1.0, 1, [(0, 0.0, 2)]), "path": str(tmp_path / "wide")}
    Path(wide["path"]).mkdir()
    DatasetStore(Path(wide["path"]) / "dataset.h5").append(
        obs=np.zeros((2, 2)),
        action=np.zeros((2, 2)),
        iteration=np.zeros(2, np.int32),
        score=np.zeros(2),
        source=np.zeros(2, np.uint8),
    )
    assert read_labels([wide], ["dagger-s0"]) is None  # 2-D actions: not steering


def _shot(size: int, ret: float, rate: float | None) -> dict:
    return {
        "dataset_size": size,
        "eval_return_mean": ret,
        "eval_success_rate": rate,
        "eval_return_std": 0.0,
        "eval_returns": [ret],
        "seconds": 30.0,
    }


def test_oneshot_numbers_and_the_empty_start_claim(tmp_path):
    finals = [(0, 0.0, 0), (10.0, 0.0, 50)]
    for seed, shot in enumerate([_shot(700, 900.0, 1.0), _shot(800, 500.0, 2 / 3), None]):
        run = _run(
            f"dadagger-s{seed}",
            "dadagger",
            0.1,
            10,
            finals,
            env=CAR,
            initial_episodes=0,
            oneshot=True,
        )
        _write_run(tmp_path, run)
        if shot:
            (tmp_path / "runs" / run["name"] / "oneshot.json").write_text(json.dumps(shot))
    write_report(tmp_path)
    with open(tmp_path / "summary.csv") as fh:
        (row,) = csv.DictReader(fh)
    assert row["oneshot_dataset_size"] == "750" and row["oneshot_return_mean"] == "700"
    assert row["oneshot_success_pct"] == "50"  # one of two seeds succeeded on every episode
    md = (tmp_path / "report.md").read_text()
    assert "| dadagger | 2 | 750 | 50 ± 50 | 700.0 ± 200.0 |" in md  # ± s.e. over the 2 seeds
    _assert_tables_name_their_plus_minus(md)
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
    for run, k in zip(runs, (1, 2, 3), strict=True):
        for row in run["metrics"]:
            row |= {"rollout_seconds": 10.0 * k, "fit_seconds": 100.0 * k, "eval_seconds": None}
    (row,) = phase_times(runs)["rows"]
    assert row["runs"] == 2 and row["rollout"] == 30.0 and row["fit"] == 300.0
    assert row["eval"] == 0.0 and row["total"] == 330.0
    assert phase_times(runs)["sweep_hours"] == pytest.approx((220 + 440 + 330) / 3600)


def test_half_cheetah_claim_counts_differences_beyond_the_seed_noise_only(tmp_path):
    cheetah = "HalfCheetah-v5"

    def finals(
        prefix: str, method: str, alpha: float, members: int, returns: list[float], queries: int
    ):
        return [
            _run(
                f"{prefix}-s{s}",
                method,
                alpha,
                members,
                [(0, None, 1000), (r, None, queries)],
                env=cheetah,
            )
            for s, r in enumerate(returns)
        ]

    runs = finals("dagger", "dagger", 1.0, 1, [4000.0, 5000.0], 20000)  # mean 4500, s.e. 500
    runs += finals("dadagger-M10-a0.1", "dadagger", 0.1, 10, [4100.0, 4200.0, 4300.0], 2000)
    runs += finals("dadagger-M25-a0.1", "dadagger", 0.1, 25, [2950.0, 3000.0, 3050.0], 2000)
    runs += finals("random-a0.1", "random", 0.1, 1, [3900.0, 4200.0, 4400.0], 2000)
    lines = "\n".join(half_cheetah_claim(summarise(runs), expert_return=9000.0))
    # 4,200 - 4,500 = -300 against 2·sqrt(500² + 57.7²) = 1,007: within the noise
    assert (
        "**dadagger-M10-a0.1**: final return 4,200 ± 58 (± s.e. over n=3 seeds) = 93.3% of "
        "DAgger's 4,500 ± 500 (n=2), with 10.0% of its queries (2,000 vs 20,000); difference "
        "-300, noise 1,007: within the noise of DAgger's: the claim **holds**"
    ) in lines
    assert "difference -1,500, noise 1,002: below DAgger's: the claim **does not hold**" in lines
    assert (
        "(**random-a0.1**)" in lines and "it **reaches** DAgger's return by the same test" in lines
    )
    assert (
        "dadagger-M10-a0.1 against it: difference +33, noise 313: **within the noise of** "
        "random's, so these runs do not show that choosing by disagreement matters"
    ) in lines
    assert (
        "dadagger-M25-a0.1 against it: difference -1,167, noise 296: **below** random's." in lines
    )
    assert "none reaches it" in lines
    alone = "\n".join(half_cheetah_claim(summarise(runs[:2])))
    assert "No finished DADAgger configuration at α=0.1" in alone
    one_seed = "\n".join(half_cheetah_claim(summarise(runs[:3])))
    assert (
        "noise unknown (one seed): not comparable with DAgger's: "
        "the claim **cannot be checked (one seed)**" in one_seed
    )
    for run in runs[:5]:
        _write_run(tmp_path, run)
    write_report(tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert "Random querying at α=0.1 did not finish: whether disagreement matters" in md


def test_car_racing_claim_compares_with_random_beside_the_paper_by_the_same_test():
    runs = [
        _run(f"dadagger-M10-a0.1-s{s}", "dadagger", 0.1, 10, [(1.0, ok, 10)], env=CAR)
        for s, ok in enumerate([1.0, 0.0])
    ]
    runs += [
        _run(f"dadagger-M25-a0.1-s{s}", "dadagger", 0.1, 25, [(1.0, 1.0, 10)], env=CAR)
        for s in range(5)
    ]
    runs += [
        _run(f"random-a0.1-s{s}", "random", 0.1, 1, [(1.0, 0.0, 10)], env=CAR) for s in range(3)
    ]
    bullets = {line[:8]: line for line in car_racing_claim(table1(summarise(runs)))}
    assert bullets["- α=0.1:"].startswith(
        "- α=0.1: ours M=10 50 ± 50 (n=2), M=25 100 ± 0 (n=5), random 0 ± 0 (n=3); "
        "paper M=10 0, M=25 60, Random 40."
    )
    # 50 - 0 against 2·50: within the noise; the paper's 0 vs 40 (± 20 each) too; 60 vs 40 too
    assert (
        "M=10 is within the noise of random (paper: within the noise of; agrees); "
        "M=25 is above random (paper: within the noise of; differs)."
    ) in bullets["- α=0.1:"]
    assert "Random querying at this α did not finish" in bullets["- α=0.2:"]


def test_test_track_claim_counts_seed_level_differences_only():
    def runs(method, alpha, members, rates):
        out = [
            _run(f"{method}-s{s}", method, alpha, members, [(1.0, 1.0, 3)], env=CAR)
            for s in range(len(rates))
        ]
        for run, rate in zip(out, rates, strict=True):
            run["test"] = {"return_mean": rate, "success_rate": rate, "returns": [0.0] * 20}
        return out

    summary = summarise(
        runs("dadagger", 0.1, 10, [1.0, 1.0, 0.9])
        + runs("random", 0.1, 1, [0.0, 0.1, 0.0])
        + runs("dagger", 1.0, 1, [1.0, 1.0, 1.0])
    )
    (row,) = [r for r in summary if r["method"] == "random"]
    assert row["test_success_se_pct"] == pytest.approx(
        100 * np.std([0, 0.1, 0], ddof=1) / math.sqrt(3)
    )
    text = "\n".join(car_racing_claim(table1(summary)))
    assert "DAgger: 100 ± 0% with 3 queries" in text
    assert (
        "M=10 97 ± 3% (3 queries; above random, within the noise of DAgger)" in text
    )  # ± s.e.: 3.3


def test_the_seed_noise_test_on_the_car_racing_tuned_figures():
    """The README's readings of results/car-racing-tuned (test success % ± s.e. over seeds)."""
    m25, m10, dagger = (80.0, 7.58288), (68.0, 13.3791), (91.0, 5.56776)
    random = {0.1: (34.0, 15.9217), 0.4: (57.0, 12.0)}
    assert stats.versus(*m25, *random[0.1]) == "above"  # 46 > 2·17.6
    assert stats.versus(*m25, *random[0.4]) == "within the noise of"  # 23 < 2·14.2 = 28.4
    assert stats.versus(*m25, *dagger) == "within the noise of"
    assert stats.versus(*m10, *random[0.1]) == "within the noise of"  # 34 < 2·20.8
    assert stats.noise(7.58288, 12.0) == pytest.approx(28.39, abs=0.01)
    assert stats.versus(1.0, None, 0.0, 0.0) == "not comparable with"
    assert stats.se([5.0]) is None and stats.se([1.0, 3.0]) == pytest.approx(1.0)


def test_labels_to_reach_and_the_normalised_area():
    labels, returns = np.array([100.0, 200.0, 300.0, 400.0]), np.array([10.0, 90.0, 70.0, 95.0])
    assert efficiency.labels_to_reach(labels, returns, 80.0) == (200.0, 400.0)  # dips below at 300
    assert efficiency.labels_to_reach(labels, returns, 5.0) == (100.0, 100.0)
    assert efficiency.labels_to_reach(labels, returns, 96.0) == (None, None)
    assert efficiency.labels_to_reach(labels, np.array([90.0, 90.0, 90.0, 10.0]), 80.0) == (
        100.0,
        None,
    )
    # flat at 10 from 0 to 100 labels (1,000), 10->90 (5,000), 90->80 at 250 (4,250): 10,250
    assert efficiency.auc_norm(labels, returns, 250.0, 100.0) == pytest.approx(10250 / (100 * 250))
    assert efficiency.auc_norm(labels, returns, 50.0, 100.0) == pytest.approx(
        0.1
    )  # before the first
    assert (
        efficiency.auc_norm(labels, returns, 401.0, 100.0) is None
    )  # the run ends before the horizon
    assert efficiency.value_at(labels, returns, 250.0) == pytest.approx(80.0)
    flat = np.array([100.0, 200.0, 200.0, 300.0])  # a spent budget: two evaluations at 200 labels
    assert efficiency.value_at(flat, returns, 200.0) == 70.0  # the latest
    assert efficiency.auc_norm(flat, returns, 200.0, 100.0) == pytest.approx((1000 + 5000) / 20000)


def _curve_run(
    name: str, method: str, alpha: float, members: int, points: list[tuple], env: str, **keys
) -> dict:
    """A finished run whose evaluations are ``(cumulative labels, return)``."""
    return _run(
        name,
        method,
        alpha,
        members,
        [(r, None, q) for q, r in points],
        env=env,
        iterations=len(points) - 1,
        **keys,
    )


def _two_env_runs() -> list[dict]:
    hop, cheetah = "Hopper-v5", "HalfCheetah-v5"
    runs = []
    for s, late in enumerate([900.0, 800.0]):  # reaches 80% of 1,000 at 300 labels in both seeds
        runs.append(
            _curve_run(
                f"sliced-M10-a0.1-{hop}-s{s}",
                "sliced",
                0.1,
                10,
                [(100, 100.0), (200, 500.0), (300, late)],
                hop,
            )
        )
        runs.append(
            _curve_run(
                f"random-a0.1-{hop}-s{s}",
                "random",
                0.1,
                1,
                [(100, 100.0), (250, 300.0), (350, 500.0 + 1000 * s)],
                hop,
            )
        )
        runs.append(
            _curve_run(
                f"dagger-{hop}-s{s}",
                "dagger",
                1.0,
                1,
                [(100, 100.0), (600, 900.0), (1100, 950.0 - 10 * s)],
                hop,
            )
        )
        runs.append(
            _curve_run(
                f"dagger-{cheetah}-s{s}",
                "dagger",
                1.0,
                1,
                [(50, 10.0), (300, 15.0), (500, 20.0)],
                cheetah,
            )
        )
    return runs


def test_label_efficiency_per_env_with_seed_level_errors(monkeypatch):
    # the rows marked recommended
    monkeypatch.setattr("dadagger.experiments.records.RECOMMENDED", "sliced")
    rows = summarise(_two_env_runs(), {"Hopper-v5": 1000.0, "HalfCheetah-v5": 100.0})
    by = {(r["env"], r["method"]): r for r in rows}
    ours, rnd, dagger = (
        by["Hopper-v5", "sliced"],
        by["Hopper-v5", "random"],
        by["Hopper-v5", "dagger"],
    )
    assert ours["recommended"] is True and rnd["recommended"] is False  # records.RECOMMENDED
    assert (
        ours["label_horizon"] == 300.0 == dagger["label_horizon"]
    )  # Hopper's smallest final count
    assert by["HalfCheetah-v5", "dagger"]["label_horizon"] == 500.0  # each env its own
    assert ours["labels_to_80pct_expert"] == 300.0 and ours["labels_to_80pct_expert_seeds"] == 2
    assert ours["labels_to_90pct_expert"] is None and ours["labels_to_90pct_expert_seeds"] == 1
    assert rnd["labels_to_80pct_expert_seeds"] == 1 and rnd["labels_to_80pct_expert"] is None
    # seed 0: 100·100 + (100+500)/2·100 + (500+900)/2·100 = 110,000; seed 1: 105,000
    assert ours["auc_norm"] == pytest.approx((110000 + 105000) / 2 / 300000)
    assert ours["auc_norm_se"] == pytest.approx(stats.se([110000 / 300000, 105000 / 300000]))
    assert by["HalfCheetah-v5", "dagger"]["pct_of_expert_return"] == pytest.approx(20.0)
    given = {
        (r["env"], r["method"]): r
        for r in summarise(_two_env_runs(), {"Hopper-v5": 1000.0}, {"Hopper-v5": 1000})
    }
    assert given["Hopper-v5", "dagger"]["auc_norm"] is not None
    assert given["Hopper-v5", "sliced"]["auc_norm"] is None  # it ends before the given horizon
    assert given["HalfCheetah-v5", "dagger"]["auc_norm"] is None  # no expert return for it


def test_the_labels_goal_is_a_share_of_the_baselines_or_bounded_by_its_run():
    def row(labels, queries=1000.0, seeds=5):
        col = "labels_to_90pct_expert"
        return {col: labels, f"{col}_seeds": seeds, "seeds": 5, "queries_mean": queries}

    assert efficiency._reach_goal(row(100.0), row(200.0), "random") == "met (0.50x random's 200)"
    assert efficiency._reach_goal(row(100.0), row(400.0), "DAgger").startswith("missed (0.25x")
    # the baseline gets there in no seed: each seed needs more than its final labels
    never = row(None, seeds=0)
    assert efficiency._reach_goal(row(700.0), never, "random").startswith("met (random gets")
    assert efficiency._reach_goal(row(800.0), never, "random").startswith("undecided")
    # in some seeds only: the mean is not bounded by the final labels
    some = row(None, seeds=4)
    assert efficiency._reach_goal(row(100.0), some, "random") == (
        "undecided (random gets there in 4/5 seeds)"
    )
    assert efficiency._reach_goal(row(None), row(100.0), "random").startswith("missed (not")


def test_expert_return_and_horizon_are_one_number_or_one_per_env():
    assert per_env(5.0, ["A"], "expert_return") == {"A": 5.0}
    assert per_env({"A": 1, "B": 2.5}, ["A", "B"], "expert_return") == {"A": 1.0, "B": 2.5}
    assert per_env(None, ["A", "B"], "expert_return") == {}
    assert per_env({"A": 3, "B": None}, ["A", "B"], "expert_return") == {"A": 3.0}  # B not known
    with pytest.raises(UserError, match="one number for a sweep of 2 envs"):
        per_env(5.0, ["A", "B"], "expert_return")
    with pytest.raises(UserError, match="not numbers"):
        per_env({"A": "high"}, ["A"], "label_horizon")


def test_report_of_a_multi_env_sweep_has_the_label_efficiency_section(tmp_path, monkeypatch):
    # the rows marked recommended
    monkeypatch.setattr("dadagger.experiments.records.RECOMMENDED", "sliced")
    for run in _two_env_runs():
        _write_run(tmp_path, run)
    (tmp_path / "sweep.yaml").write_text(
        "command: dadagger sweep le.yaml --out le\n"
        "report: {expert_return: {Hopper-v5: 1000, HalfCheetah-v5: 100}}\n"
    )
    written = write_report(tmp_path)
    assert tmp_path / "label_efficiency.png" in written and tmp_path / "runs.csv" in written
    assert (tmp_path / "label_efficiency.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (tmp_path / "report.md").read_text()
    section = md.split("## Label efficiency")[1]
    assert "### Hopper-v5" in section and "### HalfCheetah-v5" in section
    assert "Expert return 1,000.0; horizon 300 labels" in section
    row = next(
        line
        for line in section.splitlines()
        if line.startswith("| sliced M=10 α=0.1 *(recommended)*")
    )
    assert "| 300 ± 0 (2/2); stays 300 ± 0 (2/2) |" in row and "| – (1/2); stays – (1/2) |" in row
    assert row.endswith("| above | above |")  # its AUC against random's and against DAgger's
    assert (  # from 100 to 300; the header names the ± (2 seeds of every configuration)
        "| configuration | return at 167 labels (mean ± s.e., 2 seeds) | return at 233 labels "
        "(mean ± s.e., 2 seeds) | return at 300 labels (mean ± s.e., 2 seeds) |"
    ) in section
    hopper = section.split("### Hopper-v5")[1]
    equal = next(
        line
        for line in hopper.split("Return at equal labels")[1].splitlines()
        if line.startswith("| sliced")
    )
    assert equal.startswith(
        "| sliced M=10 α=0.1 *(recommended)* | 368 ± 0 (random: above; DAgger: above) |"
    )
    assert equal.endswith(
        "| 850 ± 50 (random: within the noise; DAgger: above) |"
    )  # 200 < 2·sqrt(50² + 250²)
    goals = hopper.split("Goals for the recommended rule")[1].splitlines()[2]
    assert goals == (
        "- **sliced M=10 α=0.1**: 90% of the expert in 1/2 seeds; labels <= 0.7x random's: "
        "missed (not reached in every seed); labels <= 0.2x DAgger's: missed (not reached in "
        "every seed); AUC beats random's: met (above); final return >= 95% of DAgger's with "
        "<= 10% of its labels: missed (90% with 27.3%)."
    )
    cheetah = md.split("### HalfCheetah-v5")[1].split("\n#")[0]
    assert "Goals for" not in cheetah  # no recommended rule ran there
    assert (
        "(expert return HalfCheetah-v5 100; Hopper-v5 1000)" in md
        or "(expert return Hopper-v5 1000; HalfCheetah-v5 100)" in md
    )
    with open(tmp_path / "summary.csv") as fh:
        header = next(csv.reader(fh))
    for col in (
        "env",
        "method",
        "seeds",
        "recommended",
        "labels_to_80pct_expert",
        "labels_to_90pct_expert",
        "labels_to_95pct_expert",
        "labels_to_90pct_expert_seeds",
        "auc_norm",
        "auc_norm_se",
    ):
        assert col in header


def test_report_and_figures_share_one_grouping_and_ask_the_rule(tmp_path):
    finals = [(0, 0.0, 4), (800.0, 1.0, 6)]
    a = _with_dataset(
        tmp_path,
        _run("sliced-M10-a0.2-s0", "sliced", 0.2, 10, finals, env=CAR),
        [0.0] * 6,
        n_initial=4,
    )
    b = _with_dataset(
        tmp_path,
        _run("sliced-M10-a0.2-again-s1", "sliced", 0.2, 10, finals, env=CAR),
        [0.5] * 6,
        n_initial=4,
    )  # another name, the same config: the same configuration
    c = _with_dataset(
        tmp_path,
        _run("novelty-a0.2-s0", "novelty", 0.2, 1, finals, env=CAR),
        [0.5] * 5,
        n_initial=4,
    )
    d = {**_run("dagger-s0", "dagger", 0.3, 7, finals, env=CAR), "path": str(tmp_path / "x")}
    (row, *_), panels = (
        summarise([a, b, c, d]),
        histogram_panels([a, b, c], read_labels([a, b, c], histogram_runs([a, b, c]))[0]),
    )
    assert row["method"] == "sliced" and row["seeds"] == 2
    (_, sliced) = panels  # novelty scores nothing: not the paper's M=10 panel
    assert sliced["title"] == "sliced M=10 α=0.2" and sliced["seeds"] == 2
    dagger_row = next(r for r in summarise([a, b, c, d]) if r["method"] == "dagger")
    assert dagger_row["alpha"] == 1.0 and dagger_row["members"] == 1  # the keys DAgger ignores
    assert (
        next(r for r in summarise([a, b, c, d]) if r["method"] == "sliced")["pct_of_dagger_return"]
        == 100.0
    )
    assert [_marker(r["config"]) for r in (a, c, d)] == ["o", "s", "*"]
    assert _marker({**a["config"], "method": "threshold", "threshold": 0.1}) == "^"
    assert records.rule_label({**a["config"], "method": "nowhere.py:Rule"}) == "nowhere.py:Rule"
    assert _marker({**a["config"], "method": "nowhere.py:Rule"}) == "o"  # not importable: a scorer


def test_the_experiments_modules_import_no_cycle():
    root = Path(__file__).parent.parent / "src" / "dadagger" / "experiments"
    graph = {}
    for path in root.glob("*.py"):
        tree = ast.parse(path.read_text())
        graph[path.stem] = {
            n.module.rsplit(".", 1)[-1]
            for n in ast.walk(tree)
            if isinstance(n, ast.ImportFrom)
            and (n.module or "").startswith("dadagger.experiments.")
        }
        graph[path.stem] |= {
            a.name
            for n in ast.walk(tree)
            if isinstance(n, ast.ImportFrom) and n.module == "dadagger.experiments"
            for a in n.names
        }

    def reaches(start: str, goal: str, seen: frozenset = frozenset()) -> bool:
        return any(
            m == goal or (m not in seen and reaches(m, goal, seen | {m}))
            for m in graph.get(start, ())
        )

    assert not [m for m in graph if reaches(m, m)]
    assert "report" not in graph["figures"] and "figures" in graph["report"]


def test_no_committed_result_names_a_machines_path():
    results = Path(__file__).parent.parent / "results"
    named = [
        f"{path.relative_to(results)}: {m.group(0)}"
        for path in sorted(results.rglob("*"))
        if path.suffix in (".md", ".yaml", ".csv", ".json") and path.is_file()
        for m in re.finditer(r"(?<![\w.~])/(root|home|work|tmp|Users)/\S*", path.read_text())
    ]
    assert not named


def test_test_success_figure_is_drawn_only_where_runs_were_tested(tmp_path):
    from dadagger.experiments.figures import plot_test_success

    runs = [_run("dagger-s0", "dagger", 1.0, 1, [(1.0, 1.0, 3)], env=CAR)]
    assert (
        not plot_test_success(summarise(runs), tmp_path / "none.png")
        and not (tmp_path / "none.png").exists()
    )
    runs[0]["test"] = {"return_mean": 1.0, "success_rate": 0.5, "returns": [0.0] * 2}
    assert plot_test_success(summarise(runs), tmp_path / "t.png")
    assert (tmp_path / "t.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_missed_states_diagnostic_is_drawn_where_runs_measured_it(tmp_path):
    from dadagger import run
    from dadagger.experiments.report import write_report

    base = RunConfig(
        iterations=2,
        initial_episodes=1,
        rollout_episodes=1,
        eval_episodes=1,
        num_envs=1,
        epochs=2,
        hidden=[8],
        members=3,
        alpha=0.2,
    )
    for method in ("dadagger", "random"):
        run(
            base.replace(method=method, diagnose_missed=True),
            tmp_path / "runs" / method,
            progress=False,
        )
    written = write_report(tmp_path)
    assert tmp_path / "missed.png" in written
    assert "![missed.png](missed.png)" in (tmp_path / "report.md").read_text()
    plain = tmp_path / "plain"
    run(base.replace(method="dagger"), plain / "runs" / "dagger", progress=False)
    assert plain / "missed.png" not in write_report(plain)


def test_against_an_earlier_summary_applies_the_seed_noise_test(tmp_path):
    from dadagger.experiments.report import against_markdown, read_summary, summary_csv

    def runs(offset: float) -> list[dict]:
        return [
            _run(f"{m}-s{s}", m, 0.5, 1, [(0.0, None, 10), (r + offset, None, 30)])
            for m, rets in (("dagger", [10.0, 12.0, 14.0]), ("random", [1.0, 2.0, 3.0]))
            for s, r in enumerate(rets)
        ]

    before = tmp_path / "summary.csv"
    before.write_text(summary_csv(summarise(runs(0.0))))
    old = read_summary(before)
    assert old[0]["configuration"] == "random"
    old[0].pop("final_return_se")  # an older summary.csv: only the population std
    now = summarise(runs(0.0))
    now[1] = summarise(runs(10.0))[1]  # dagger: 10 higher, far beyond its se of 1.15
    md = "\n".join(against_markdown(now, old, "summary.csv"))
    assert "| random | 2.0 ± 0.6 | 2.0 ± 0.6 | within the noise |" in md  # se from the std
    assert "| dagger | 12.0 ± 1.2 | 22.0 ± 1.2 | above |" in md
    assert "final return, now against before: 1 within the noise, 1 above (of 2" in md
    assert "test success" not in md  # no run was tested
    with pytest.raises(UserError, match=r"not a summary\.csv"):
        (tmp_path / "x.csv").write_text("a,b\n1,2\n")
        read_summary(tmp_path / "x.csv")


def _curve_value(labels: np.ndarray, returns: np.ndarray, x: float) -> float:
    """The report's curve at ``x`` labels, recomputed independently: linear between
    evaluations, flat at the first evaluation's return from 0 labels."""
    return float(np.interp(x, np.r_[0.0, labels], np.r_[returns[0], returns]))


def test_every_figure_recomputes_from_curves_csv_and_runs_csv(tmp_path, monkeypatch):
    """curves.csv (one row per run and iteration) with runs.csv is enough to recompute the
    report's numbers: each run's final figures, summary.csv's AUC and the return at equal
    labels that report.md prints, here with numpy alone."""
    monkeypatch.setattr("dadagger.experiments.records.RECOMMENDED", "sliced")
    for run in _two_env_runs():
        _write_run(tmp_path, run)
    (tmp_path / "sweep.yaml").write_text(
        "command: dadagger sweep le.yaml --out le\n"
        "report: {expert_return: {Hopper-v5: 1000, HalfCheetah-v5: 100}}\n"
    )
    assert tmp_path / "curves.csv" in write_report(tmp_path)
    with open(tmp_path / "curves.csv") as fh:
        rows = list(csv.DictReader(fh))
    with open(tmp_path / "runs.csv") as fh:
        per_run = {r["name"]: r for r in csv.DictReader(fh)}
    with open(tmp_path / "summary.csv") as fh:
        summary = {r["configuration"]: r for r in csv.DictReader(fh)}
    assert {r["name"] for r in rows} == set(per_run)
    curve: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name in per_run:
        mine = sorted((r for r in rows if r["name"] == name), key=lambda r: int(r["iteration"]))
        labels = np.array([float(r["cumulative_queries"]) for r in mine])
        returns = np.array([float(r["eval_return_mean"]) for r in mine])
        curve[name] = labels, returns
        assert int(mine[-1]["iteration"]) == int(per_run[name]["iterations_done"])
        assert labels[-1] == float(per_run[name]["queries"])
        assert returns[-1] == pytest.approx(float(per_run[name]["final_return"]), rel=1e-5)
    md = (tmp_path / "report.md").read_text()
    _assert_tables_name_their_plus_minus(md)
    experts = {"Hopper-v5": 1000.0, "HalfCheetah-v5": 100.0}
    for config, row in summary.items():
        names = [n for n in per_run if re.sub(r"-s\d+$", "", n) == config]
        horizon, expert = float(row["label_horizon"]), experts[row["env"]]
        aucs = []
        for n in names:  # the trapezoid area over [0, horizon], over expert × horizon
            x, y = curve[n]
            xs = np.r_[0.0, x[x < horizon], horizon]
            ys = np.array([_curve_value(x, y, v) for v in xs])
            aucs.append(float(np.sum(np.diff(xs) * (ys[1:] + ys[:-1]) / 2)) / (expert * horizon))
        assert float(row["auc_norm"]) == pytest.approx(np.mean(aucs), rel=1e-5), config
        assert float(row["auc_norm_se"]) == pytest.approx(
            np.std(aucs, ddof=1) / math.sqrt(len(aucs)), rel=1e-5, abs=1e-9
        )
    # the equal-labels tables: each cell's mean ± s.e., from the curves
    for env in experts:
        table = md.split(f"### {env}")[1].split("Return at equal labels")[1].split("\n\n")[1]
        header, _, *body = table.splitlines()
        points = [
            float(x.replace(",", "")) for x in re.findall(r"return at ([\d,]+) labels", header)
        ]
        assert points, header
        for line in body:
            cells = [c.strip() for c in line.strip("|").split("|")]
            label = cells[0].removesuffix(" *(recommended)*")
            (config,) = [
                c for c, r in summary.items() if r["env"] == env and label in (c, _human(r))
            ]
            names = [n for n in per_run if re.sub(r"-s\d+$", "", n) == config]
            for x, cell in zip(points, cells[1:], strict=True):
                values = [_curve_value(*curve[n], x) for n in names]
                mean, err = re.match(r"([\d,.-]+) ± ([\d,.]+)", cell).groups()
                assert float(mean.replace(",", "")) == pytest.approx(np.mean(values), abs=0.5)
                assert float(err.replace(",", "")) == pytest.approx(
                    np.std(values, ddof=1) / math.sqrt(len(values)), abs=0.5
                )


def _human(row: dict) -> str:
    """summary.csv's row as the tables name a configuration when its rule's name is unique."""
    return records.rule_label(
        {"method": row["method"], "members": int(row["members"]), "alpha": float(row["alpha"])}
    )


def test_every_table_names_its_plus_minus_as_the_standard_error(tmp_path):
    runs = [
        _run(f"dadagger-s{s}", "dadagger", 0.5, 5, [(0.0, 0.0, 5), (r, 1.0, 30)])
        for s, r in enumerate([10.0, 20.0, 30.0])
    ]
    for run in runs:
        _write_run(tmp_path, run)
    write_report(tmp_path)
    md = (tmp_path / "report.md").read_text()
    summary = md.split("## Summary")[1].split("\n\n")[1].splitlines()
    assert "| final return (mean ± s.e., 3 seeds) |" in summary[0]
    assert "| success % (mean ± s.e., 3 seeds) |" in summary[0]
    assert "| 20.0 ± 5.8 |" in summary[2]  # sample std 10 / sqrt(3), not the population 8.2
    assert "± std" not in md and "(± std" not in md
    _assert_tables_name_their_plus_minus(md)


def _assert_tables_name_their_plus_minus(md: str) -> None:
    """Every table with a ± in a cell says in its header which ± it is."""
    tables = [b for b in md.split("\n\n") if b.startswith("|")]
    assert tables
    for table in tables:
        header, _, *body = table.splitlines()
        if any("±" in line for line in body):
            assert "s.e." in header, table


def test_dagger_is_drawn_as_its_points_not_a_line_through_label_counts_it_never_had():
    """label_efficiency.png: a configuration with few evaluations in view is its per-iteration
    means (labels and return, each ± s.e.), not the interpolated curve of the others."""
    from dadagger.experiments.figures import _as_points

    (dagger,) = [
        c for c in records.configurations(_two_env_runs()) if c.reference and c.env == "Hopper-v5"
    ]
    labels, labels_se, mean, err = efficiency.iteration_points(dagger)
    assert labels.tolist() == [100.0, 600.0, 1100.0] and labels_se.tolist() == [0.0] * 3
    assert mean.tolist() == [100.0, 900.0, 945.0] and err[2] == pytest.approx(5.0)
    assert _as_points(labels, right=1.25 * 350)  # the other rules end by 350 labels
    assert not _as_points(np.arange(0, 100, 10.0), right=100)


def test_curves_csv_reads_back_as_run_records():
    """read_curves gives curves.csv back as the run records the efficiency functions take:
    the keys the sweep varies in the config, every iteration's figures in the metrics."""
    from dadagger.experiments.curves import curves_csv, read_curves

    runs = _two_env_runs()
    back = {r["name"]: r for r in read_curves(curves_csv(runs))}
    assert set(back) == {r["name"] for r in runs}
    for run in runs:
        mine = back[run["name"]]
        assert mine["config"]["method"] == run["config"]["method"]
        assert mine["config"]["seed"] == run["config"]["seed"]
        assert mine["config"]["alpha"] == run["config"]["alpha"]  # a key the sweep varies
        for x, y in zip(efficiency.return_curve(mine), efficiency.return_curve(run), strict=True):
            assert x.tolist() == pytest.approx(y.tolist(), rel=1e-6)
    not_started = {**runs[0], "name": "late-s0", "metrics": [], "status": "not started"}
    assert "late-s0" not in curves_csv([*runs, not_started])  # no iteration, no row
