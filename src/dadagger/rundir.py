"""A run directory: lock, atomic metadata, checkpoints with checksums, and the resume state.

``state.json`` is the commit point of each iteration: it is written (atomically) last, after the
dataset and the checkpoint, and ``metrics.csv`` is rewritten from it, so after a crash the run
resumes from the last iteration that ``state.json`` records.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import io
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dadagger.atomic import atomic_write_bytes, atomic_write_json
from dadagger.errors import UserError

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
    """Owns one run directory while the run holds its lock."""

    def __init__(self, path: str | Path, *, on_commit: Callable[[], None] | None = None) -> None:
        self.path = Path(path)
        self.on_commit = on_commit  # called after each commit (a sweep ships it from there)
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

    def read_state(self) -> dict[str, Any] | None:
        path = self.path / "state.json"
        if not path.exists():
            return None
        try:
            return json.loads(path.read_text())
        except ValueError as exc:
            raise UserError(f"{path}: damaged ({exc})") from None

    def commit(self, state: dict[str, Any]) -> None:
        atomic_write_json(self.path / "state.json", state)
        self.write_metrics(state["metrics"])
        if self.on_commit is not None:
            self.on_commit()

    def write_metrics(self, rows: list[dict[str, Any]]) -> None:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=METRIC_COLUMNS, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(row.get(k)) for k in METRIC_COLUMNS})
        atomic_write_bytes(self.path / "metrics.csv", buf.getvalue().encode())

    def save_checkpoint(self, name: str, net_state: dict[str, torch.Tensor]) -> dict[str, str]:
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

    def save_array(self, name: str, array: np.ndarray) -> dict[str, str]:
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

    def load_array(self, entry: dict[str, str]) -> np.ndarray:
        path = self.path / entry["file"]
        if not path.exists() or sha256_file(path) != entry["sha256"]:
            raise UserError(f"{path}: missing, or does not match its checksum in state.json")
        return np.load(path, allow_pickle=False)

    def past_scores(self, state: dict[str, Any], before: int) -> np.ndarray:
        """The disagreement of every state visited in the committed iterations before ``before``."""
        parts = [self.load_array(e) for e in state.get("scores", []) if e["iteration"] < before]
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

    def rollouts_entry(self, iteration: int) -> dict[str, Any] | None:
        """The state.json entry (iteration, file, sha256) of a saved roll-out; None if none."""
        path = self.rollouts_path(iteration)
        if not path.exists():
            return None
        return {
            "iteration": iteration,
            "file": str(path.relative_to(self.path)),
            "sha256": sha256_file(path),
        }

    def load_checkpoint(self, entry: dict[str, str]) -> dict[str, torch.Tensor]:
        path = self.path / entry["file"]
        if not path.exists():
            raise UserError(f"{path}: checkpoint missing")
        if sha256_file(path) != entry["sha256"]:
            raise UserError(
                f"{path}: checkpoint does not match its checksum in state.json (damaged or altered)"
            )
        return torch.load(path, map_location="cpu", weights_only=True)


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if value != value else repr(value)
    return str(value)
