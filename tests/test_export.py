"""Export: the labelled states as Parquet (pandas, Hugging Face datasets, and back, bitwise), the
recorded roll-outs as a Minari dataset (minari's own loader); recording changes nothing else."""

import json
import os
import signal
import subprocess
import sys

import datasets
import minari
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from dadagger import run
from dadagger.errors import UserError
from dadagger.interfaces.cli import app
from dadagger.storage.data import DatasetStore
from dadagger.storage.export import export_minari, export_parquet, read_parquet_dataset
from tests.conftest import tiny
from tests.test_metric_sinks import _assert_tensorboard_equals_csv

PIXELS = {
    "env": "dadagger/PixelPoint-v0",
    "expert": "pixel-point",
    "hidden": [8],
    "cnn_channels": [4, 4],
}


def _store(path):
    store = DatasetStore(path / "dataset.h5")
    return {name: store[name] for name in store.columns}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A point-mass run and a pixel run (images, privileged expert input), roll-outs recorded."""
    root = tmp_path_factory.mktemp("runs")
    run(tiny(record_rollouts=True), root / "point", progress=False)
    run(tiny(record_rollouts=True, **PIXELS), root / "pixels", progress=False)
    return root


@pytest.mark.parametrize("name", ["point", "pixels"])
def test_parquet_reads_back_in_pandas_datasets_and_exactly_in_our_reader(runs, tmp_path, name):
    columns = _store(runs / name)
    out = export_parquet(runs / name, tmp_path / "labels.parquet")
    n = len(columns["obs"])
    flat = {k: v.reshape(n, -1) if v.ndim > 1 else v for k, v in columns.items()}
    frame = pd.read_parquet(out)
    assert list(frame["source_name"]) == [("initial", "queried")[s] for s in columns["source"]]
    hf = datasets.Dataset.from_parquet(str(out)).with_format("numpy")
    for name_, expected in flat.items():
        assert np.array_equal(
            np.stack(frame[name_].to_numpy()) if expected.ndim > 1 else frame[name_].to_numpy(),
            expected,
            equal_nan=True,
        ), name_
        assert np.array_equal(hf[name_], expected, equal_nan=True), name_
    back = read_parquet_dataset(out)
    assert sorted(back) == sorted(columns)
    for k, v in columns.items():
        assert (
            back[k].dtype == v.dtype
            and back[k].shape == v.shape
            and back[k].tobytes() == v.tobytes()
        ), k
    meta = json.loads(pq.read_schema(out).metadata[b"dadagger"])
    assert meta["config"] == json.loads((runs / name / "config.json").read_text())
    assert meta["columns"]["obs"]["shape"] == list(columns["obs"].shape[1:])


def test_parquet_holds_only_the_committed_rows(tmp_path):
    run(tiny(iterations=1), tmp_path / "run", progress=False)
    committed = _store(tmp_path / "run")
    store = DatasetStore(
        tmp_path / "run" / "dataset.h5"
    )  # labels of an iteration that then crashed
    store.append(
        **{k: v[:3] for k, v in committed.items()} | {"iteration": np.full(3, 2, np.int32)}
    )
    back = read_parquet_dataset(export_parquet(tmp_path / "run", tmp_path / "labels.parquet"))
    assert back["obs"].tobytes() == committed["obs"].tobytes() and 2 not in back["iteration"]


def _minari(runs, name, root, monkeypatch):
    dataset_id = export_minari(runs / name, root)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return dataset_id, minari.load_dataset(dataset_id)


@pytest.mark.parametrize("name", ["point", "pixels"])
def test_minari_episodes_are_the_recorded_roll_outs_with_the_expert_labels(
    runs, tmp_path, monkeypatch, name
):
    dataset_id, data = _minari(runs, name, tmp_path / "minari", monkeypatch)
    assert dataset_id == f"dadagger/{name}-v0"
    state = json.loads((runs / name / "state.json").read_text())
    assert [e["iteration"] for e in state["rollouts"]] == [0, 1, 2]
    records = [dict(np.load(runs / name / e["file"])) for e in state["rollouts"]]
    episodes = list(data.iterate_episodes())
    assert all(len(r["lengths"]) == len(r["seeds"]) for r in records)
    assert len(episodes) == sum(len(r["lengths"]) for r in records) == 1 + 2 * 2
    steps = {k: np.concatenate([r[k] for r in records]) for k in ("obs", "actions", "rewards")}
    assert np.array_equal(np.concatenate([e.observations[:-1] for e in episodes]), steps["obs"])
    assert np.array_equal(np.concatenate([e.actions for e in episodes]), steps["actions"])
    assert np.array_equal(np.concatenate([e.rewards for e in episodes]), steps["rewards"])
    assert all(e.terminations[-1] or e.truncations[-1] for e in episodes)
    assert all(
        len(e.observations) == len(e.actions) + 1 == len(e.infos["queried"]) for e in episodes
    )
    # the labels on the queried steps are the dataset's rows of their iteration, in order
    labelled = _store(runs / name)
    for i in range(3):
        eps = [e for e in episodes if e.infos["iteration"][0] == i]
        asked = np.concatenate([e.infos["queried"] for e in eps])
        rows = labelled["iteration"] == i
        assert asked.sum() == rows.sum() > 0
        assert np.array_equal(
            np.concatenate([e.observations for e in eps])[asked], labelled["obs"][rows]
        )
        assert np.array_equal(
            np.concatenate([e.infos["expert_action"] for e in eps])[asked], labelled["action"][rows]
        )
        assert np.isnan(np.concatenate([e.infos["expert_action"] for e in eps])[~asked]).all()
    assert data.spec.env_spec.id == (PIXELS["env"] if name == "pixels" else "dadagger/PointMass-v0")


def test_recording_roll_outs_changes_nothing_the_run_computes(runs, tmp_path):
    plain = run(tiny(), tmp_path / "plain", progress=False)
    recorded = json.loads((runs / "point" / "state.json").read_text())["metrics"]
    strip = [
        [{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in rows]
        for rows in (plain.metrics, recorded)
    ]
    assert strip[0] == strip[1]
    assert (
        DatasetStore(tmp_path / "plain" / "dataset.h5").checksum()
        == DatasetStore(runs / "point" / "dataset.h5").checksum()
    )
    assert not (tmp_path / "plain" / "rollouts").exists()


ARGS = [
    "--env",
    "dadagger/PointMass-v0",
    "--expert",
    "point-mass",
    "--iterations",
    "2",
    "--initial-episodes",
    "1",
    "--rollout-episodes",
    "2",
    "--eval-episodes",
    "2",
    "--members",
    "5",
    "--alpha",
    "0.2",
    "--epochs",
    "3",
    "--hidden",
    "16",
    "16",
    "--activation",
    "tanh",
    "--lr-schedule",
    "constant",
    "--num-envs",
    "2",
    "--record-rollouts",
    "--log",
    "tensorboard",
    "--quiet",
]


def _cli(out, crash=None, resume=False):
    env = os.environ | ({"DADAGGER_CRASH_AT": crash} if crash else {})
    args = [
        sys.executable,
        "-m",
        "dadagger.interfaces.cli",
        "run",
        *ARGS,
        "--out",
        str(out),
        *(["--resume"] if resume else []),
    ]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=180, check=False)


@pytest.mark.parametrize(
    "crash", ["fit:1", "commit:2"]
)  # iteration 0's labels stored; iteration 1 recorded
def test_a_killed_and_resumed_run_records_each_roll_out_once_as_an_uninterrupted_one(
    runs, tmp_path, crash
):
    killed = _cli(tmp_path / "run", crash)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    resumed = _cli(tmp_path / "run", resume=True)
    assert resumed.returncode == 0, resumed.stderr
    state = json.loads((tmp_path / "run" / "state.json").read_text())
    reference = json.loads((runs / "point" / "state.json").read_text())
    assert [e["iteration"] for e in state["rollouts"]] == [0, 1, 2]
    assert [e["sha256"] for e in state["rollouts"]] == [e["sha256"] for e in reference["rollouts"]]
    assert sorted(p.name for p in (tmp_path / "run" / "rollouts").iterdir()) == [
        f"iter_000{i}.npz" for i in range(3)
    ]
    _assert_tensorboard_equals_csv(tmp_path / "run")


def test_export_command_and_its_errors(runs, tmp_path, monkeypatch):
    cli = CliRunner()
    done = cli.invoke(
        app,
        [
            "export",
            str(runs / "point"),
            "--format",
            "parquet",
            "--out",
            str(tmp_path / "a.parquet"),
        ],
    )
    assert done.exit_code == 0, done.output
    assert len(read_parquet_dataset(tmp_path / "a.parquet")["obs"]) == len(
        _store(runs / "point")["obs"]
    )
    done = cli.invoke(
        app,
        [
            "export",
            str(runs / "point"),
            "--format",
            "minari",
            "--out",
            str(tmp_path / "m"),
            "--dataset-id",
            "mine/point-v2",
        ],
    )
    assert done.exit_code == 0 and "mine/point-v2" in done.output, done.output
    run(tiny(iterations=1), tmp_path / "plain", progress=False)
    with pytest.raises(UserError, match=r"not recorded.*--record-rollouts"):
        export_minari(tmp_path / "plain", tmp_path / "m")
    with pytest.raises(UserError, match="already exists"):
        export_minari(runs / "point", tmp_path / "m", "mine/point-v2")
    with pytest.raises(UserError, match="not a run directory"):
        export_parquet(tmp_path / "nothing", tmp_path / "b.parquet")
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    with pytest.raises(UserError, match="pip install pyarrow"):
        export_parquet(runs / "point", tmp_path / "b.parquet")
    monkeypatch.setitem(sys.modules, "minari", None)
    with pytest.raises(UserError, match="pip install minari"):
        export_minari(runs / "point", tmp_path / "m2")
