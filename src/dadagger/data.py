"""The aggregated dataset: samples with provenance, stored in ``dataset.h5``, crash-safe.

Every append writes a complete new file beside the old one, fsyncs it and renames it over the
old one, so the file on disk is always either the old or the new dataset, never a mix; a SHA-256
of the contents, kept in the file and in the run's state, detects damage. Columns: ``obs``,
``action`` (expert labels), ``iteration`` (0 = initial data), ``score`` (disagreement, NaN where
not scored), ``source`` (0 initial expert episodes, 1 queried), and ``expert_input`` for experts
that label from a privileged record.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import h5py
import numpy as np

from dadagger.errors import UserError
from dadagger.faults import crash_point

SOURCES = {"initial": 0, "queried": 1}


class DatasetStore:
    """In-memory columns mirrored to an HDF5 file; ``append`` returns once the file is durable."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.columns: dict[str, np.ndarray] = {}
        self.path.with_name(self.path.name + ".tmp").unlink(missing_ok=True)  # a crashed write
        if self.path.exists():
            self.columns = _read(self.path)

    def __len__(self) -> int:
        return len(self.columns["obs"]) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def append(self, **batch: np.ndarray) -> None:
        n = len(batch["obs"])
        if any(len(v) != n for v in batch.values()):
            raise ValueError("all columns of a batch need the same length")
        if self.columns and set(batch) != set(self.columns):
            raise ValueError(f"batch columns {sorted(batch)} differ from the store's {sorted(self.columns)}")
        merged = {k: np.concatenate([self.columns[k], v]) if self.columns else np.asarray(v)
                  for k, v in batch.items()}
        _write_atomic(self.path, merged)
        self.columns = merged

    def checksum(self) -> str:
        return content_sha256(self.columns)


def content_sha256(columns: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(columns):
        arr = np.ascontiguousarray(columns[name])
        h.update(f"{name}:{arr.dtype.str}:{arr.shape}".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def _write_atomic(path: Path, columns: dict[str, np.ndarray]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        for name, arr in columns.items():
            big = arr.ndim > 1 and arr.size > 1 << 16
            f.create_dataset(name, data=arr, compression="lzf" if big else None)
        f.attrs["rows"] = len(columns["obs"])
        f.attrs["sha256"] = content_sha256(columns)
        f.attrs["sources"] = "initial=0,queried=1"
    fsync(tmp)
    crash_point("write")
    os.replace(tmp, path)
    fsync(path.parent)


def _read(path: Path) -> dict[str, np.ndarray]:
    try:
        with h5py.File(path, "r") as f:
            columns = {name: f[name][()] for name in f.keys()}
            expected = str(f.attrs["sha256"])
    except (OSError, KeyError) as exc:
        raise UserError(f"{path}: damaged or not a dadagger dataset ({exc})") from None
    if content_sha256(columns) != expected:
        raise UserError(f"{path}: contents do not match their checksum (the file was altered or damaged)")
    return columns


def fsync(path: Path) -> None:
    """Flush a file's (or a directory's entries') bytes to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
