"""Metric sinks: TensorBoard holds metrics.csv's numbers under SB3/CleanRL tags at step = cumulative
expert queries, once per iteration across resumes; W&B is optional and asked for explicitly."""

import csv
import sys
import types

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from dadagger import run
from dadagger.errors import UserError
from dadagger.interfaces.metric_sinks import scalars
from tests.conftest import tiny

# metrics.csv column -> one of its tags
COLUMNS = {
    "eval_return_mean": "eval/mean_reward",
    "eval_episode_length": "eval/mean_ep_length",
    "eval_success_rate": "eval/success_rate",
    "train_loss": "train/loss",
    "val_loss": "train/val_loss",
    "queries": "dadagger/queries",
    "cumulative_queries": "dadagger/cumulative_queries",
    "dataset_size": "dadagger/dataset_size",
    "mean_score": "dadagger/mean_score",
    "iteration": "dadagger/iteration",
    "fit_seconds": "time/fit_seconds",
}


def _csv(path):
    with (path / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def _events(path):
    acc = EventAccumulator(str(path / "tb"), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _assert_tensorboard_equals_csv(path):
    rows, events = _csv(path), _events(path)
    assert len(rows) == 3
    for column, tag in COLUMNS.items():
        expected = [
            (int(r["cumulative_queries"]), np.float32(r[column])) for r in rows if r[column] != ""
        ]
        assert expected, column
        assert events[tag] == expected, tag
    assert events["charts/episodic_return"] == events["eval/mean_reward"]
    assert not any(r["selected_mean_score"] == "" for r in rows[1:])  # scored iterations are logged
    assert "dadagger/selected_mean_score" in events


def test_tensorboard_holds_the_metrics_csv_numbers_at_cumulative_queries(tmp_path):
    run(tiny(log=["tensorboard"]), tmp_path, progress=False)
    _assert_tensorboard_equals_csv(tmp_path)
    assert _csv(tmp_path)[0]["mean_score"] == ""  # iteration 0 is not scored: no point, not a NaN


def test_resumes_and_a_sink_added_on_resume_show_each_iteration_once(tmp_path):
    run(tiny(iterations=1), tmp_path, progress=False)  # no sink yet
    assert not (tmp_path / "tb").exists()
    run(
        tiny(iterations=1, log=["tensorboard"]), tmp_path, resume=True, progress=False
    )  # finished: backfills
    run(tiny(iterations=2, log=["tensorboard"]), tmp_path, resume=True, progress=False)  # extends
    assert len(list((tmp_path / "tb").iterdir())) == 2
    _assert_tensorboard_equals_csv(tmp_path)


class FakeWandb(types.ModuleType):
    """The slice of the wandb API the sink uses; remembers what it was given."""

    def __init__(self, summary=None):
        super().__init__("wandb")
        self.inits, self.logged, self.summary = [], [], summary or {}

    def init(self, **kwargs):
        self.inits.append(kwargs)
        fake = self
        return types.SimpleNamespace(
            summary=self.summary,
            log=lambda d: fake.logged.append(d),
            define_metric=lambda *a, **k: None,
            finish=lambda: None,
        )


def test_wandb_logs_each_committed_row_once_and_resumes_its_run(tmp_path, monkeypatch):
    fake = FakeWandb()
    monkeypatch.setitem(sys.modules, "wandb", fake)
    result = run(tiny(log=["csv", "wandb"]), tmp_path, progress=False)
    assert fake.logged == [scalars(r) for r in result.metrics]
    run_id = (tmp_path / "wandb_id").read_text()
    assert fake.inits[0]["id"] == run_id and fake.inits[0]["config"]["log"] == ["csv", "wandb"]
    again = FakeWandb(summary={"dadagger/iteration": 2})  # what W&B holds of the run
    monkeypatch.setitem(sys.modules, "wandb", again)
    result = run(tiny(iterations=3, log=["csv", "wandb"]), tmp_path, resume=True, progress=False)
    assert again.logged == [scalars(result.metrics[-1])] and again.inits[0]["id"] == run_id


def test_a_sink_that_is_not_installed_or_not_known_stops_with_the_fix(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb raises ImportError
    with pytest.raises(UserError, match="pip install wandb"):
        run(tiny(log=["wandb"]), tmp_path / "a", progress=False)
    assert not (tmp_path / "a" / "state.json").exists()
    with pytest.raises(UserError, match="log must be a list of one of csv, tensorboard, wandb"):
        tiny(log=["mlflow"])
