"""Shipping a run's commits to a directory its worker does not see (the Ray backend without
shared storage), without Ray: the queue is a list applied as it fills."""

import json
from pathlib import Path

import pytest

from dadagger.algorithm.loop import run
from dadagger.experiments.ray_backend import Shipper, _files, apply_commit, pack, unpack
from tests.conftest import tiny


class _AppliedQueue:
    """A queue whose every put is written at once into ``home`` (what the sweep's driver does
    with Ray's queue), remembering the iteration each commit carried."""

    def __init__(self, home: Path) -> None:
        self.home, self.completed = home, []

    def put(self, item) -> None:
        _, changed, manifest = item
        apply_commit(self.home, changed, manifest)
        self.completed.append(json.loads((self.home / "state.json").read_text())["completed"])


def _contents(run: Path) -> dict[str, bytes]:
    return {rel: (run / rel).read_bytes() for rel in _files(run)}


def test_shipped_commits_rebuild_the_run_and_a_resume_from_them_ends_as_a_run_in_place(tmp_path):
    cfg = tiny(iterations=3)
    in_place = tmp_path / "in-place"
    run(cfg, in_place, progress=False)

    home, worker = tmp_path / "home", tmp_path / "worker-1"
    queue = _AppliedQueue(home)
    run(cfg.replace(iterations=1), worker, progress=False, on_commit=Shipper(worker, "r", queue))
    assert queue.completed == [0, 1]  # every commit shipped, in order
    assert _contents(home) == _contents(worker)

    # a second worker starts from what reached home, as a lost run is resubmitted
    again = tmp_path / "worker-2" / "r"
    unpack(pack(home), again)
    run(cfg, again, resume=True, progress=False, on_commit=Shipper(again, "r", queue))
    assert queue.completed == [0, 1, 2, 3]
    assert _contents(home) == _contents(again)
    ours, theirs = (json.loads((p / "state.json").read_text()) for p in (home, in_place))
    assert ours["dataset_sha256"] == theirs["dataset_sha256"]
    assert [m["eval_return_mean"] for m in ours["metrics"]] == [
        m["eval_return_mean"] for m in theirs["metrics"]
    ]


def test_a_commit_is_applied_state_last_and_removes_what_the_run_removed(tmp_path, monkeypatch):
    from dadagger.experiments import ray_backend

    written = []
    real = ray_backend.atomic_write_bytes
    monkeypatch.setattr(
        ray_backend, "atomic_write_bytes", lambda p, b: (written.append(p.name), real(p, b))
    )
    run_dir = tmp_path / "r"
    apply_commit(
        run_dir,
        {"a/x.bin": b"1", "state.json": b"{}", "old": b"o"},
        ["a/x.bin", "old", "state.json"],
    )
    apply_commit(run_dir, {"state.json": b'{"completed": 1}'}, ["a/x.bin", "state.json"])
    assert written == ["x.bin", "old", "state.json", "state.json"]
    assert sorted(_files(run_dir)) == ["a/x.bin", "state.json"]
    assert pack(tmp_path / "nothing") is None  # nothing committed: nothing to send
    with pytest.raises(ValueError, match="outside its run directory"):
        apply_commit(run_dir, {"../escape": b"x"}, [])
    assert not (tmp_path / "escape").exists()
