"""A run directory: lock, atomic metadata, checkpoints with checksums, and the resume state.

``state.json`` is the commit point of each iteration: it is written (atomically) last, after the
dataset and the checkpoint, and ``metrics.csv`` is rewritten from it, so after a crash the run
resumes from the last iteration that ``state.json`` records.
"""

from __future__ import annotations

import csv
import fcntl
import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

import torch

from dadagger.data import fsync
from dadagger.errors import UserError

METRIC_COLUMNS = [
    "iteration", "visited_states", "queries", "cumulative_queries", "dataset_size",
    "eval_return_mean", "eval_return_std", "eval_success_rate", "eval_episode_length",
    "train_loss", "val_loss", "mean_score", "selected_mean_score",
    "rollout_seconds", "score_seconds", "query_seconds", "fit_seconds", "eval_seconds",
]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    fsync(tmp)
    os.replace(tmp, path)
    fsync(path.parent)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class RunDir:
    """Owns one run directory while the run holds its lock."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        (self.path / "checkpoints").mkdir(exist_ok=True)
        self._lock_file = open(self.path / ".lock", "w")  # noqa: SIM115 (held for the run's life)
        try:
            fcntl.flock(self._lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(f"{self.path}: another dadagger process is using this run directory") from None

    def close(self) -> None:
        self._lock_file.close()

    @property
    def config_path(self) -> Path:
        return self.path / "config.json"

    @property
    def dataset_path(self) -> Path:
        return self.path / "dataset.h5"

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
        torch.save(net_state, buf)
        atomic_write_bytes(path, buf.getvalue())
        return {"file": str(path.relative_to(self.path)), "sha256": hashlib.sha256(buf.getvalue()).hexdigest()}

    def load_checkpoint(self, entry: dict[str, str]) -> dict[str, torch.Tensor]:
        path = self.path / entry["file"]
        if not path.exists():
            raise UserError(f"{path}: checkpoint missing")
        if sha256_file(path) != entry["sha256"]:
            raise UserError(f"{path}: checkpoint does not match its checksum in state.json (damaged or altered)")
        return torch.load(path, map_location="cpu", weights_only=True)


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if value != value else repr(value)
    return str(value)
