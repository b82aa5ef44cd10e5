"""Sweeps: grid expansion and naming (pure), backends that agree, failures that stay local,
and a sweep killed mid-way that finishes every run exactly once when started again."""

from __future__ import annotations

import csv
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from dadagger.config import RunConfig
from dadagger.errors import UserError
from dadagger.experiments.sweep import (
    completed_iteration,
    expand,
    list_presets,
    load_sweep,
    parse_sweep,
    run_sweep,
)
from dadagger.storage.rundir import RunDir

PAPER_GRID = [
    {"method": ["dadagger"], "members": [10, 25], "alpha": [0.1, 0.2, 0.4]},
    {"method": ["random"], "alpha": [0.1, 0.2, 0.4]},
    {"method": ["dagger"]},
]


def test_paper_grid_expands_to_ten_configurations_per_seed():
    runs = expand({"iterations": 1}, PAPER_GRID, [0, 1, 2, 3, 4])
    names = [n for n, _ in runs]
    assert len(runs) == 10 * 5 == len(set(names))
    assert {"dadagger-M10-a0.1-s0", "dadagger-M25-a0.4-s4", "random-a0.2-s3", "dagger-s1"} <= set(
        names
    )
    by_name = dict(runs)
    assert (
        by_name["dadagger-M25-a0.2-s2"].members == 25
        and by_name["dadagger-M25-a0.2-s2"].alpha == 0.2
    )
    assert by_name["dadagger-M25-a0.2-s2"].seed == 2
    assert by_name["dagger-s1"].alpha == 1.0 and by_name["dagger-s1"].members == 1
    assert by_name["random-a0.4-s0"].members == 1
    assert names[:10] == [n for n in names if n.endswith("-s0")]  # seed-major


def test_keys_a_method_ignores_collapse_duplicates():
    grid = [
        {"method": ["dagger"], "alpha": [0.1, 0.2], "members": [10, 25]},
        {"method": ["random"], "alpha": [0.3], "members": [10, 25]},
        {"method": ["dagger"]},
    ]
    assert [n for n, _ in expand({}, grid, [0, 1])] == [
        "dagger-s0",
        "random-s0",
        "dagger-s1",
        "random-s1",
    ]


def test_names_carry_every_varying_key_and_stay_filesystem_safe():
    grid = [
        {
            "method": ["dadagger"],
            "lr": [1e-3, 1e-2],
            "hidden": [[64], [64, 64]],
            "env": ["dadagger/PointMass-v0"],
        }
    ]
    names = [n for n, _ in expand({"alpha": 0.2}, grid, [7])]
    assert names == [
        "dadagger-lr0.001-hidden64-s7",
        "dadagger-lr0.001-hidden64x64-s7",
        "dadagger-lr0.01-hidden64-s7",
        "dadagger-lr0.01-hidden64x64-s7",
    ]
    env_names = [
        n
        for n, _ in expand(
            {},
            [{"env": ["dadagger/PointMass-v0", "dadagger/Chain-v0"], "expert": ["point-mass"]}],
            [0],
        )
    ]
    assert env_names == ["dadagger-PointMass-v0-s0", "dadagger-Chain-v0-s0"]
    assert all("/" not in n and " " not in n for n in env_names)
    starts = [{"start": "line"}, {"start": "random"}]
    reset = [
        n for n, _ in expand({}, [{"method": ["dagger"], "rollout_reset_options": starts}], [0])
    ]
    assert reset == ["dagger-startline-s0", "dagger-startrandom-s0"]


def test_ensemble_members_matter_to_every_method():
    runs = expand({"uncertainty": "ensemble"}, [{"method": ["dagger"], "members": [3, 5]}], [0])
    assert [n for n, _ in runs] == ["dagger-M3-s0", "dagger-M5-s0"]


@pytest.mark.parametrize(
    "data, message",
    [
        ({"grid": [{"nope": [1]}]}, "unknown key"),
        ({"grid": [{"alpha": []}]}, "empty list"),
        ({"grid": [{"seed": [1, 2]}]}, "seeds"),
        ({"seeds": []}, "seeds"),
        ({"grid": [{"alpha": [2.0]}]}, "alpha"),
        ({"bogus": 1}, "unknown key"),
    ],
)
def test_bad_sweep_files_are_user_errors(data, message):
    with pytest.raises(UserError, match=message):
        parse_sweep(data, source="test.yaml")


def test_presets_are_listed_described_and_valid():
    presets = list_presets()
    assert {"smoke", "car-racing-paper", "half-cheetah-paper", "dataset-construction-paper"} <= set(
        presets
    )
    assert all(text for text in presets.values())
    for name in presets:
        assert load_sweep(name).runs
    car = dict(load_sweep("car-racing-paper").runs)
    assert len(car) == 50 and car["dadagger-M10-a0.1-s4"].iterations == 10
    assert car["dagger-s0"].env == "dadagger/CarRacing-v0" and car["dagger-s0"].bins == 20
    cheetah = dict(load_sweep("half-cheetah-paper").runs)
    assert len(cheetah) == 50 and cheetah["dagger-s0"].hidden == [256, 128]
    tuned = dict(load_sweep("car-racing-tuned").runs)
    assert set(tuned) == set(car) and tuned["dagger-s0"].test_episodes == 20
    assert not tuned["dagger-s0"].class_weighting and car["dagger-s0"].class_weighting
    empty_start = load_sweep("dataset-construction-paper").runs
    assert [c.initial_episodes for _, c in empty_start] == [0, 0, 0]
    tuned_start = load_sweep("dataset-construction-tuned").runs
    assert all(
        c.initial_episodes == 0 and c.oneshot and c.test_episodes == 20 for _, c in tuned_start
    )


def test_unknown_sweep_name_is_a_clear_error(tmp_path):
    with pytest.raises(UserError, match="neither a preset"):
        load_sweep("no-such-preset")
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump({"base": {"iterations": 1}, "grid": [{"method": ["dagger"]}]}))
    assert [n for n, _ in load_sweep(path).runs] == ["dagger-s0"]


def _metrics(path: Path) -> list[dict]:
    with open(path / "metrics.csv") as fh:
        return [
            {k: v for k, v in row.items() if not k.endswith("_seconds")}
            for row in csv.DictReader(fh)
        ]


def _check_finished_once(out: Path, names: list[str], iterations: int) -> None:
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(names)
    for name in names:
        rows = _metrics(out / "runs" / name)
        assert [int(r["iteration"]) for r in rows] == list(range(iterations + 1)), name
        assert completed_iteration(out / "runs" / name) == iterations


@pytest.fixture(scope="module")
def local_smoke(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local")
    lines: list[str] = []
    outcome = run_sweep(
        load_sweep("smoke"), out, backend="local", workers=2, progress=False, log=lines.append
    )
    assert not outcome.failed and len(outcome.finished) == 8
    assert sum(line.endswith(": queued") for line in lines) == 8
    assert (
        sum(": started" in line for line in lines)
        == sum(": finished" in line for line in lines)
        == 8
    )
    return out


def test_local_sweep_writes_every_run_and_skips_them_next_time(local_smoke):
    sweep = load_sweep("smoke")
    _check_finished_once(local_smoke, [n for n, _ in sweep.runs], 2)
    saved = yaml.safe_load((local_smoke / "sweep.yaml").read_text())
    assert list(saved["runs"]) == [n for n, _ in sweep.runs]
    assert saved["command"].startswith("dadagger sweep smoke --out")
    lines: list[str] = []
    again = run_sweep(
        sweep, local_smoke, backend="local", workers=2, progress=False, log=lines.append
    )
    assert (
        len(again.skipped) == 8 and not again.finished and all("skipped" in line for line in lines)
    )


def test_ray_backend_gives_the_same_metrics(local_smoke, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        outcome = run_sweep(
            load_sweep("smoke"), tmp_path, backend="ray", progress=False, log=lambda _: None
        )
    finally:
        ray.shutdown()
    assert not outcome.failed and len(outcome.finished) == 8
    for name, _ in load_sweep("smoke").runs:
        assert _metrics(tmp_path / "runs" / name) == _metrics(local_smoke / "runs" / name), name


def test_a_failed_or_locked_run_is_reported_and_the_rest_go_on(tmp_path):
    sweep = parse_sweep(
        {
            "base": {
                "iterations": 1,
                "initial_episodes": 1,
                "eval_episodes": 1,
                "num_envs": 1,
                "epochs": 1,
                "hidden": [8],
            },
            "grid": [
                {"method": ["dagger", "random"]},
                {"method": ["dadagger"], "expert": ["no_such_module:expert"]},
            ],
        }
    )
    names = [n for n, _ in sweep.runs]
    assert names == [
        "dagger-expertpoint-mass-s0",
        "random-expertpoint-mass-s0",
        "dadagger-expertno_such_module_expert-s0",
    ]
    lock = RunDir(tmp_path / "runs" / names[1])  # another process holds this run
    lines: list[str] = []
    try:
        outcome = run_sweep(sweep, tmp_path, workers=2, progress=False, log=lines.append)
    finally:
        lock.close()
    assert outcome.finished == [names[0]]
    assert set(outcome.failed) == set(names[1:])
    assert "another dadagger process" in outcome.failed[names[1]]
    assert "cannot import" in outcome.failed[names[2]]
    assert any(line.startswith(f"{names[1]}: failed:") and "for now" in line for line in lines)
    cli = subprocess.run(
        [
            sys.executable,
            "-m",
            "dadagger.interfaces.cli",
            "sweep",
            str(tmp_path / "sweep.yaml"),
            "--out",
            str(tmp_path),
            "--quiet",
            "--workers",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert cli.returncode == 1 and f"{names[2]}: failed" in cli.stderr
    assert completed_iteration(tmp_path / "runs" / names[1]) == 1  # the lock is gone: it ran


def _wait_for_locks(runs: Path, timeout: float = 20.0) -> None:
    """Until no (orphaned) worker holds a run directory's lock."""
    deadline = time.monotonic() + timeout
    for lock in runs.glob("*/.lock"):
        with open(lock) as fh:
            while True:
                try:
                    fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    fcntl.flock(fh, fcntl.LOCK_UN)
                    break
                except BlockingIOError:
                    assert time.monotonic() < deadline, (
                        f"{lock} still held after the sweep was killed"
                    )
                    time.sleep(0.1)


def test_a_killed_sweep_finishes_every_run_exactly_once_when_restarted(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "dadagger.interfaces.cli",
        "sweep",
        "smoke",
        "--out",
        str(tmp_path),
        "--workers",
        "2",
    ]
    proc = subprocess.Popen(
        cmd,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        for line in proc.stderr:
            if ": finished in" in line:
                break
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    names = [n for n, _ in load_sweep("smoke").runs]
    done = [n for n in names if completed_iteration(tmp_path / "runs" / n) == 2]
    assert 1 <= len(done) < len(names)  # the kill came mid-sweep
    _wait_for_locks(tmp_path / "runs")
    again = subprocess.run([*cmd, "--quiet"], capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert again.stderr.count("finished earlier, skipped") == len(done)
    _check_finished_once(tmp_path, names, 2)


def test_only_selects_runs_by_name():
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "dadagger.interfaces.cli",
            "sweep",
            "smoke",
            "--dry-run",
            "--only",
            "dagger-*",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0 and done.stdout.split() == ["dagger-s0", "dagger-s1"]
    none = subprocess.run(
        [
            sys.executable,
            "-m",
            "dadagger.interfaces.cli",
            "sweep",
            "smoke",
            "--dry-run",
            "--only",
            "nope",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert none.returncode == 2 and "no run of smoke matches" in none.stderr


def test_a_multi_env_sweep_names_runs_by_env_not_by_the_keys_that_follow_it():
    base = {"iterations": 1}
    grid = [
        {
            "env": "dadagger/PointMass-v0",
            "expert": "point-mass",
            "hidden": [[16]],
            "method": ["random", "dadagger"],
            "alpha": [0.1, 0.2],
        },
        {"env": "dadagger/Chain-v0", "expert": "chain", "hidden": [[8]], "method": ["dagger"]},
    ]
    names = [name for name, _ in expand(base, grid, [0])]
    assert names == [
        "random-PointMass-v0-a0.1-s0",
        "random-PointMass-v0-a0.2-s0",
        "dadagger-PointMass-v0-a0.1-s0",
        "dadagger-PointMass-v0-a0.2-s0",
        "dagger-Chain-v0-s0",
    ]


def test_benchmark_v2_pairs_every_rule_with_random_on_every_env():
    from dadagger.experiments import records

    runs = load_sweep("benchmark-v2").runs
    configs = [c.to_dict() for _, c in runs]
    envs = {(c["env"], json.dumps(c["env_kwargs"])) for c in configs}
    assert len(envs) == 5 and len(runs) == 5 * 9 * 10  # 9 configurations, 10 seeds
    keys = {records.group_key(c) for c in configs}
    for c in configs:
        assert c["diagnose_missed"] and c["oneshot_labels"]
        if c["method"] not in ("random", "dagger"):
            assert records.counterpart_key(c, "random") in keys, c["method"]
    aa = [c for c in configs if (c.get("rule_kwargs") or {}).get("stream")]
    assert len(aa) == 5 * 10 and all(c["method"] == "random" for c in aa)
    assert load_sweep("benchmark-v2").report["test"] == "paired"


def test_committed_results_are_of_the_presets_as_shipped():
    """Each results folder made by a preset holds that preset's sweep: the same base, grid,
    seeds and every run's config, so a reader's rerun is the run that made the report."""
    folders = sorted(Path(__file__).parent.parent.glob("results/*/sweep.yaml"))
    checked = 0
    for path in folders:
        saved = yaml.safe_load(path.read_text())
        name = saved["command"].removeprefix("dadagger sweep ").split(" --out")[0]
        try:
            preset = load_sweep(name)
        except UserError:
            continue  # a sweep file of its own, not a preset
        assert (saved["base"], saved["grid"], saved["seeds"]) == (
            preset.base,
            preset.grid,
            preset.seeds,
        ), path
        assert {n for n, _ in preset.runs} == set(saved["runs"]), path
        # every key the record has (keys added since it was written are not in it; the preset
        # pins the recipe those runs had, which the base and grid above compare)
        assert {n: {k: c.to_dict()[k] for k in saved["runs"][n]} for n, c in preset.runs} == {
            n: {k: RunConfig.from_dict(c).to_dict()[k] for k in c} for n, c in saved["runs"].items()
        }, path
        checked += 1
    assert checked >= 5
