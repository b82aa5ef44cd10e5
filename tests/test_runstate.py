"""The typed run state: a run's state.json reads and writes back unchanged, keys of other versions
survive, damage is named in one line, and a dataset that does not continue the commit is refused."""

import json
import re

import numpy as np
import pytest

from dadagger import run
from dadagger.errors import UserError
from dadagger.storage.data import DatasetStore
from dadagger.storage.runstate import RunState
from dadagger.storage.verify import verify
from tests.conftest import tiny


def test_a_runs_state_json_reads_and_writes_back_byte_for_byte(tmp_path):
    cfg = tiny(iterations=1, record_rollouts=True, test_episodes=2, oneshot=True)
    run(cfg, tmp_path, progress=False)
    text = (tmp_path / "state.json").read_text()
    state = RunState.read(tmp_path)
    assert state is not None
    assert json.dumps(state.to_json(), indent=2, sort_keys=True) + "\n" == text
    assert json.loads(text).keys() == {
        "completed",
        "metrics",
        "checkpoints",
        "dataset_rows",
        "dataset_sha256",
        "best",
        "scores",
        "rollouts",
        "test",
        "oneshot",
    }
    assert (state.completed, len(state.checkpoints), len(state.metrics)) == (1, 2, 2)
    assert state.cumulative_queries == state.dataset_rows == len(DatasetStore(tmp_path / "dataset"))
    assert [e["iteration"] for e in state.committed_rollouts()] == [0, 1]
    assert state.best.checkpoint is not None and state.test is not None
    assert RunState.read(tmp_path / "nowhere") is None
    assert RunState.completed_in(tmp_path) == 1 and RunState.completed_in(tmp_path / "no") == -1


def test_keys_of_other_versions_are_kept():
    saved = {
        "completed": -1,
        "metrics": [],
        "checkpoints": [],
        "dataset_rows": 0,
        "best": {"iteration": None, "eval_return_mean": None},
        "from_a_later_version": {"x": 1},
    }
    assert RunState.from_json(saved).to_json() == saved


@pytest.mark.parametrize(
    "text, message",
    [
        ("{", "Expecting property name"),
        ('{"completed": 0, "best": {}}', "no metrics, checkpoints, dataset_rows"),
        (
            '{"completed": "0", "metrics": [], "checkpoints": [], "dataset_rows": 0, "best": {}}',
            "completed must be an integer",
        ),
        (
            '{"completed": 0, "metrics": [], "checkpoints": [{"file": 1}], "dataset_rows": 0,'
            ' "best": {}}',
            "an entry of checkpoints needs file and sha256",
        ),
    ],
)
def test_a_damaged_state_json_is_named_in_one_line(tmp_path, text, message):
    (tmp_path / "state.json").write_text(text)
    with pytest.raises(UserError, match=re.escape(f"state.json: damaged ({message}")):
        RunState.read(tmp_path)
    problems = verify(tmp_path)  # one line each, no traceback
    assert any(p.startswith(f"state.json: {message}") for p in problems), problems


def test_rows_beyond_the_commit_must_be_the_next_iterations(tmp_path):
    cfg = tiny(iterations=1)
    run(cfg, tmp_path, progress=False)
    store = DatasetStore(tmp_path / "dataset")
    rows = store.rows_of_iteration(1)
    assert rows is not None
    store.append(**(rows | {"iteration": np.full(len(rows["iteration"]), 7, np.int32)}))
    with pytest.raises(
        UserError, match=re.escape("rows beyond state.json's are not iteration 2's")
    ):
        run(cfg.replace(iterations=2), tmp_path, resume=True, progress=False)
