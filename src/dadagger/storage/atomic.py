"""Crash-safe file writes, the one way this package replaces a file: write beside it, fsync,
rename over it, fsync the directory, so the file on disk is always the old or the new one."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from dadagger.faults import crash_point


@contextmanager
def replacing(path: Path, *, crash: str | None = None) -> Iterator[Path]:
    """A temporary path beside ``path`` for the block to write; after it, that file becomes
    ``path`` durably. ``crash`` names a fault-injection point between the fsync and the rename."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    yield tmp
    fsync(tmp)
    if crash:
        crash_point(crash)
    os.replace(tmp, path)
    fsync(path.parent)


def atomic_write_bytes(path: Path, data: bytes, *, mode: int = 0o644) -> None:
    """``path`` holds ``data``, durably; ``mode`` (e.g. 0o600 for a token) from its creation on."""
    with replacing(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def fsync(path: Path) -> None:
    """Flush a file's (or a directory's entries') bytes to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
