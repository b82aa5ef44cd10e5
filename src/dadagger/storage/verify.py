"""Integrity check of a run directory: config, state, dataset and checkpoints against each other."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from dadagger.config import RunConfig
from dadagger.errors import UserError
from dadagger.storage.data import DatasetStore
from dadagger.storage.rundir import sha256_file
from dadagger.storage.runstate import FILE, RunState


def verify(path: str | Path) -> list[str]:
    """Every problem found in the run directory ``path`` (empty: consistent)."""
    path = Path(path)
    if not path.is_dir():
        return [f"{path}: not a directory"]
    problems: list[str] = []
    try:
        RunConfig.from_dict(json.loads((path / "config.json").read_text()), source="config.json")
    except (OSError, ValueError, UserError) as exc:
        problems.append(f"config.json: {exc}")
    try:
        state = RunState.from_json(json.loads((path / FILE).read_bytes()))
    except (OSError, ValueError) as exc:
        return [*problems, f"state.json: {exc}"]
    problems += _check_dataset(path, state)
    best = [state.best.checkpoint] if state.best.checkpoint is not None else []
    for entry in [*state.checkpoints, *best]:
        file = path / entry["file"]
        if not file.exists():
            problems.append(f"{entry['file']}: missing")
        elif sha256_file(file) != entry["sha256"]:
            problems.append(f"{entry['file']}: checksum mismatch (damaged or altered)")
    problems += _check_metrics(path, state)
    return problems


def _check_dataset(path: Path, state: RunState) -> list[str]:
    try:
        store = DatasetStore(path / "dataset", check="contents")  # every row hashed again
    except UserError as exc:
        return [str(exc)]
    n = state.dataset_rows
    if len(store) < n:
        return [f"dataset: {len(store)} rows, state.json records {n}"]
    if state.dataset_sha256 is None or not store.verify_prefix(n, state.dataset_sha256):
        return ["dataset: the committed rows do not match the checksum in state.json"]
    iterations = store["iteration"][:n] if n else np.zeros(0, int)  # small: 4 bytes a row
    problems = []
    for row in state.metrics:
        labelled = int(np.sum(iterations == row["iteration"]))
        if labelled != row["queries"]:
            problems.append(
                f"iteration {row['iteration']}: {labelled} labels in the dataset, "
                f"metrics say {row['queries']}"
            )
    return problems


def _check_metrics(path: Path, state: RunState) -> list[str]:
    try:
        with (path / "metrics.csv").open() as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        return [f"metrics.csv: {exc}"]
    iterations = [int(r["iteration"]) for r in rows]
    expected = [r["iteration"] for r in state.metrics]
    return (
        []
        if iterations == expected
        else [f"metrics.csv: iterations {iterations}, state.json has {expected}"]
    )
