"""A run directory: lock, config, atomic metadata, checkpoints with checksums, and the committed
state (``RunState``) a run resumes from.

``state.json`` is the commit point of each iteration: it is written (atomically) last, after the
dataset and the checkpoint, and ``metrics.csv`` is rewritten from it, so after a crash the run
resumes from the last iteration that ``state.json`` records. Labels bought in the iteration a
crash cut short are the dataset's rows beyond the committed ones: a resumed run re-uses them.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import io
import json
import shutil
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from dadagger.algorithm.rollout import Episodes, rollout_record
from dadagger.config import RunConfig, resume_refusals
from dadagger.errors import UserError
from dadagger.faults import crash_point
from dadagger.storage.atomic import atomic_write_bytes, atomic_write_json
from dadagger.storage.data import DatasetStore
from dadagger.storage.runstate import FILE, Best, FileEntry, IterationFile, RunState

METRIC_COLUMNS = [
    "iteration",
    "visited_states",
    "queries",
    "cumulative_queries",
    "dataset_size",
    "eval_return_mean",
    "eval_return_std",
    "eval_success_rate",
    "eval_episode_length",
    "train_loss",
    "val_loss",
    "mean_score",
    "selected_mean_score",
    "rollout_seconds",
    "score_seconds",
    "query_seconds",
    "fit_seconds",
    "eval_seconds",
    "wrong_share",
    "missed_wrong_share",
    "diagnostic_queries",
    "error_capture",
]


def check_dir_path(path: Path, option: str) -> None:
    """Refuse a directory path that is a file, or lies under one, with a message naming
    ``option``."""
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                raise UserError(
                    f"{option} {path}: {'' if p == path else f'{p} '}exists and is not a directory"
                )
            return


def sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class RunDir:
    """Owns one run directory while the run holds its lock; after :meth:`open`, the run's config
    (``cfg``) and its committed state (``state``), which each commit moves on."""

    def __init__(self, path: str | Path, *, on_commit: Callable[[], None] | None = None) -> None:
        self.path = Path(path)
        self.on_commit = on_commit  # called after each commit (a sweep ships it from there)
        self.cfg: RunConfig | None = None
        self.state = RunState()
        check_dir_path(self.path, "--out")
        # what this call creates, so that a run failing before it records anything can take it away
        self._made_dirs = [p for p in (self.path, *self.path.parents) if not p.exists()][::-1]
        self._made = [p for p in (self.path / "checkpoints", self.path / ".lock") if not p.exists()]
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            (self.path / "checkpoints").mkdir(exist_ok=True)
            self._lock_file = open(self.path / ".lock", "w")  # noqa: SIM115 (held for the run's life)
        except OSError as exc:
            raise UserError(
                f"--out {self.path}: cannot create the run directory ({exc.strerror})"
            ) from None
        try:
            fcntl.flock(self._lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock_file.close()
            raise UserError(
                f"{self.path}: another dadagger process is using this run directory"
            ) from None

    def close(self, *, remove_created: bool = False) -> None:
        """Release the lock; ``remove_created``: also remove what this RunDir created (for a run
        that failed before recording anything)."""
        self._lock_file.close()
        if not remove_created:
            return
        if self._made_dirs:  # the directory is this call's own, with everything in it
            shutil.rmtree(self._made_dirs[0], ignore_errors=True)
            return
        for path in reversed(self._made):
            with contextlib.suppress(OSError):
                path.rmdir() if path.is_dir() else path.unlink()

    @property
    def config_path(self) -> Path:
        return self.path / "config.json"

    @property
    def dataset_path(self) -> Path:
        """The dataset's segment directory (runs of older versions: ``dataset.h5`` beside it)."""
        return self.path / "dataset"

    def read_state(self) -> RunState | None:
        return RunState.read(self.path)

    def open(self, cfg: RunConfig, *, resume: bool) -> RunState:
        """Take up the run of ``cfg`` here: a new one, or (``resume``) the one the directory
        holds, whose saved config must allow ``cfg`` (rewritten where an extendable key differs);
        returns the state it goes on from."""
        saved = self.read_state()
        if (self.config_path.exists() or DatasetStore.exists(self.dataset_path)) and not resume:
            raise UserError(
                f"{self.path} already holds a run: pass --resume to continue it, or another --out"
            )
        if self.config_path.exists():
            # through RunConfig, so keys added to it since the run started take their defaults
            old = RunConfig.from_dict(
                json.loads(self.config_path.read_text()), str(self.config_path)
            )
            refusals = resume_refusals(old, cfg, (saved or RunState()).completed)
            if refusals:
                raise UserError(f"{self.config_path}: " + "; ".join(refusals))
            if old != cfg:
                atomic_write_json(self.config_path, cfg.to_dict())
        self.cfg, self.state = cfg, saved or RunState()
        if saved is not None:  # without a row of an iteration killed before its commit
            self.write_metrics(saved.metrics, unless_same=True)
        return self.state

    def check_dataset(self, store: DatasetStore) -> None:
        """Refuse a dataset that lacks the committed rows, or holds rows beyond them other than
        the labels the next iteration bought before a crash."""
        state = self.state
        if state.completed >= 0:
            # a segment changed after the last commit (a crash mid-append, a hand edit) is hashed
            # again
            store.check_contents(newer_than=(self.path / FILE).stat().st_mtime)
            if state.dataset_sha256 is None or not store.verify_prefix(
                state.dataset_rows, state.dataset_sha256
            ):
                raise UserError(
                    f"{self.dataset_path}: does not match state.json (damaged, or from another run)"
                )
        beyond = np.arange(state.dataset_rows, len(store))
        if len(beyond):
            with store.columns["iteration"] as column:
                foreign = np.any(column.take(beyond) != state.next_iteration)
            if foreign:
                raise UserError(
                    f"{self.dataset_path}: rows beyond state.json's are not iteration "
                    f"{state.next_iteration}'s (damaged, or from another run)"
                )

    def write_config(self) -> None:
        """config.json, once: written when the expert has answered well (before the first paid
        labels: a directory with labels holds a run)."""
        if not self.config_path.exists():
            atomic_write_json(self.config_path, self._cfg.to_dict())

    def record_rollouts(
        self,
        i: int,
        eps: Episodes,
        picked: np.ndarray,
        labels: np.ndarray | None,
        scores: np.ndarray,
    ) -> None:
        """With ``record_rollouts``: iteration i's episodes and the expert's labels on them in
        rollouts/iter_NNNN.npz, committed (``state.rollouts``) with the iteration."""
        if self._cfg.record_rollouts and eps.steps is not None:  # None: nothing was played
            self.save_rollouts(i, rollout_record(eps, picked, labels, scores))

    def commit_iteration(
        self,
        row: dict[str, Any],
        *,
        scores: np.ndarray,
        weights: dict[str, torch.Tensor],
        store: DatasetStore,
        shots: Sequence[dict[str, Any]] = (),
    ) -> None:
        """Iteration ``row["iteration"]``'s files (its scores, config, checkpoints, and where it
        made one-shot refits, shots.json: all of the run's so far), then state.json, its commit
        point: a crash before it leaves the last commit as it was (a resumed iteration makes the
        same refits again)."""
        i, state = row["iteration"], self.state
        scored = state.scores
        if len(scores) and not np.isnan(scores).all():  # the calibrated rule's history
            scored += (_of_iteration(i, self.save_array(f"scores_{i:04d}", scores)),)
        self.write_config()
        checkpoint = self.save_checkpoint(f"iter_{i:04d}", weights)
        best = state.best
        if best.beaten_by(row["eval_return_mean"]):
            best = Best(i, row["eval_return_mean"], self.save_checkpoint("best", weights))
        recorded = self.rollouts_entry(i) if self._cfg.record_rollouts else None
        if shots:
            atomic_write_json(self.path / "shots.json", [*state.shots, *shots])
        crash_point("commit")
        self.state = replace(
            state,
            completed=i,
            metrics=(*state.metrics, row),
            checkpoints=(*state.checkpoints, checkpoint),
            best=best,
            scores=scored,
            rollouts=state.rollouts if recorded is None else (*state.rollouts, recorded),
            dataset_rows=len(store),
            dataset_sha256=store.checksum(),
            shots=(*state.shots, *shots),
        )
        self.commit(self.state)

    def finish(self, name: Literal["test", "oneshot"], record: dict[str, Any]) -> None:
        """A post-loop result (``test``, ``oneshot``) in ``NAME.json`` and state.json."""
        state = self.state
        self.state = (
            replace(state, test=record) if name == "test" else replace(state, oneshot=record)
        )
        atomic_write_json(self.path / f"{name}.json", record)
        self.commit(self.state)

    def commit(self, state: RunState) -> None:
        """state.json, the commit point, after metrics.csv: killed between the two, a run holds
        one metrics row beyond its commit (rewritten when it resumes), never one short of it, so
        a run whose state.json says it is finished has every row."""
        self.write_metrics(state.metrics)
        crash_point("state")
        atomic_write_json(self.path / FILE, state.to_json())
        if self.on_commit is not None:
            self.on_commit()

    @property
    def _cfg(self) -> RunConfig:
        if self.cfg is None:
            raise RuntimeError("RunDir.open() first")
        return self.cfg

    def write_metrics(self, rows: Iterable[dict[str, Any]], *, unless_same: bool = False) -> None:
        """metrics.csv of ``rows``; ``unless_same``: left untouched where it holds them already."""
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=METRIC_COLUMNS, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(row.get(k)) for k in METRIC_COLUMNS})
        path, text = self.path / "metrics.csv", buf.getvalue().encode()
        if unless_same and path.exists() and path.read_bytes() == text:
            return
        atomic_write_bytes(path, text)

    def save_checkpoint(self, name: str, net_state: dict[str, torch.Tensor]) -> FileEntry:
        path = self.path / "checkpoints" / f"{name}.pt"
        buf = io.BytesIO()
        if any(v.device.type != "cpu" for v in net_state.values()):
            # CPU copies, so that the weights of a run fitted on a GPU load (and resume) anywhere
            net_state = type(net_state)((k, v.cpu()) for k, v in net_state.items())
        torch.save(net_state, buf)
        atomic_write_bytes(path, buf.getvalue())
        return {
            "file": str(path.relative_to(self.path)),
            "sha256": hashlib.sha256(buf.getvalue()).hexdigest(),
        }

    def save_array(self, name: str, array: np.ndarray) -> FileEntry:
        """``arrays/NAME.npy`` written atomically; the entry (file, sha256) goes in state.json."""
        (self.path / "arrays").mkdir(exist_ok=True)
        buf = io.BytesIO()
        np.save(buf, array, allow_pickle=False)
        path = self.path / "arrays" / f"{name}.npy"
        atomic_write_bytes(path, buf.getvalue())
        return {
            "file": str(path.relative_to(self.path)),
            "sha256": hashlib.sha256(buf.getvalue()).hexdigest(),
        }

    def load_array(self, entry: FileEntry) -> np.ndarray:
        path = self.path / entry["file"]
        if not path.exists() or sha256_file(path) != entry["sha256"]:
            raise UserError(f"{path}: missing, or does not match its checksum in state.json")
        return np.load(path, allow_pickle=False)

    def past_scores(self, before: int) -> np.ndarray:
        """The disagreement of every state visited in the committed iterations before ``before``."""
        parts = [self.load_array(e) for e in self.state.scores_before(before)]
        return np.concatenate(parts) if parts else np.zeros(0)

    def rollouts_path(self, iteration: int) -> Path:
        return self.path / "rollouts" / f"iter_{iteration:04d}.npz"

    def save_rollouts(self, iteration: int, record: dict[str, np.ndarray]) -> None:
        """One iteration's recorded roll-out (``record_rollouts``), written atomically; a resumed
        iteration writes the same file again, so there is one per iteration."""
        path = self.rollouts_path(iteration)
        path.parent.mkdir(exist_ok=True)
        buf = io.BytesIO()
        # numeric columns only: read back with allow_pickle=False. The keys are column names,
        # never savez's own allow_pickle, which is why the checker's objection does not apply.
        np.savez(buf, **record)  # type: ignore[arg-type]
        atomic_write_bytes(path, buf.getvalue())

    def rollouts_entry(self, iteration: int) -> IterationFile | None:
        """The state.json entry (iteration, file, sha256) of a saved roll-out; None if none."""
        path = self.rollouts_path(iteration)
        if not path.exists():
            return None
        return {
            "iteration": iteration,
            "file": str(path.relative_to(self.path)),
            "sha256": sha256_file(path),
        }

    def load_checkpoint(self, entry: FileEntry) -> dict[str, torch.Tensor]:
        path = self.path / entry["file"]
        if not path.exists():
            raise UserError(f"{path}: checkpoint missing")
        if sha256_file(path) != entry["sha256"]:
            raise UserError(
                f"{path}: checkpoint does not match its checksum in state.json (damaged or altered)"
            )
        return torch.load(path, map_location="cpu", weights_only=True)


def _of_iteration(iteration: int, entry: FileEntry) -> IterationFile:
    return {"iteration": iteration, "file": entry["file"], "sha256": entry["sha256"]}


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if value != value else repr(value)
    return str(value)
