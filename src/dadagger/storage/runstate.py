"""A run directory's committed state (``state.json``), typed: what its last commit holds, and so
where the run resumes. The loop, ``dadagger verify``, ``export``, sweeps and the soak read it here.

The file (JSON, sorted keys; the format of every version, so old runs resume): ``completed``,
the last committed iteration (-1: none); ``metrics``, one row per committed iteration;
``checkpoints``, each iteration's weights (``file``, ``sha256``); ``dataset_rows`` and
``dataset_sha256``, the committed prefix of the dataset and its chained checksum; ``best``, the
iteration with the highest evaluation return so far (``iteration``, ``eval_return_mean``, and its
checkpoint's ``file`` and ``sha256``; both None before any evaluation); and, once there are any,
``scores`` and ``rollouts`` (per-iteration files: ``iteration``, ``file``, ``sha256``),
``shots`` (the one-shot refits at fixed label counts, committed with the iteration that reached
each) and ``test`` and ``oneshot`` (the post-loop results). Keys of other versions are kept as
they are.

>>> saved = {"completed": 0, "metrics": [{"iteration": 0, "queries": 40}],
...          "checkpoints": [{"file": "checkpoints/iter_0000.pt", "sha256": "ab"}],
...          "dataset_rows": 40, "dataset_sha256": "cd",
...          "best": {"iteration": 0, "eval_return_mean": -3.5,
...                   "file": "checkpoints/best.pt", "sha256": "ef"}}
>>> state = RunState.from_json(saved)
>>> state.next_iteration, state.cumulative_queries, state.best.iteration
(1, 40, 0)
>>> state.to_json() == saved
True
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict, cast

from dadagger.errors import UserError

FILE = "state.json"


class FileEntry(TypedDict):
    """A file of the run directory (relative path) and the SHA-256 of its bytes."""

    file: str
    sha256: str


class IterationFile(FileEntry):
    """One iteration's file: its disagreement scores, or its recorded roll-out."""

    iteration: int


@dataclass(frozen=True)
class Best:
    """The best iterate so far on the evaluation episodes (ties: the later one)."""

    iteration: int | None = None
    eval_return_mean: float | None = None
    checkpoint: FileEntry | None = None

    def beaten_by(self, eval_return_mean: float | None) -> bool:
        """Whether an iteration evaluated at ``eval_return_mean`` (None: not evaluated) is the
        new best."""
        return eval_return_mean is not None and (
            self.iteration is None
            or self.eval_return_mean is None
            or eval_return_mean >= self.eval_return_mean
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "iteration": self.iteration,
            "eval_return_mean": self.eval_return_mean,
            **(self.checkpoint or {}),
        }


@dataclass(frozen=True)
class RunState:
    """``state.json`` (see the module's docstring); ``RunState()`` is a run with no commit."""

    completed: int = -1
    metrics: tuple[dict[str, Any], ...] = ()
    checkpoints: tuple[FileEntry, ...] = ()
    dataset_rows: int = 0
    dataset_sha256: str | None = None
    best: Best = Best()
    scores: tuple[IterationFile, ...] = ()
    rollouts: tuple[IterationFile, ...] = ()
    shots: tuple[dict[str, Any], ...] = ()
    test: dict[str, Any] | None = None
    oneshot: dict[str, Any] | None = None
    other: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def read(cls, run_dir: str | Path) -> RunState | None:
        """The state committed in ``run_dir`` (None: nothing committed yet); a damaged file
        raises a ``UserError`` that names it."""
        path = Path(run_dir) / FILE
        try:
            return cls.from_json(json.loads(path.read_bytes()))
        except FileNotFoundError:
            return None
        except ValueError as exc:
            raise UserError(f"{path}: damaged ({exc})") from None

    @staticmethod
    def completed_in(run_dir: str | Path) -> int:
        """The last committed iteration of the run in ``run_dir`` (-1: none, or unreadable),
        read alone: cheap enough to poll."""
        try:
            completed = json.loads((Path(run_dir) / FILE).read_bytes())["completed"]
        except (OSError, ValueError, KeyError, TypeError):
            return -1
        return completed if isinstance(completed, int) and not isinstance(completed, bool) else -1

    @classmethod
    def from_json(cls, obj: object) -> RunState:
        """The state of a parsed state.json; ValueError names what does not fit."""
        rest = dict(_object(obj, "state.json"))
        known = {name: rest.pop(name) for name in _FIELDS if name in rest}
        if missing := [name for name in _REQUIRED if name not in known]:
            raise ValueError(f"no {', '.join(missing)}")
        best = _object(known["best"], "best")
        checkpoint = {k: v for k, v in best.items() if k not in ("iteration", "eval_return_mean")}
        return cls(
            completed=_int(known["completed"], "completed"),
            metrics=tuple(_row(row) for row in _list(known, "metrics")),
            checkpoints=tuple(_entry(e, "checkpoints") for e in _list(known, "checkpoints")),
            dataset_rows=_int(known["dataset_rows"], "dataset_rows"),
            dataset_sha256=_optional_str(known.get("dataset_sha256"), "dataset_sha256"),
            best=Best(
                iteration=_optional_int(best.get("iteration"), "best's iteration"),
                eval_return_mean=_optional_number(best.get("eval_return_mean"), "best's return"),
                checkpoint=_entry(checkpoint, "best") if checkpoint else None,
            ),
            scores=tuple(_iteration_entry(e, "scores") for e in _list(known, "scores")),
            rollouts=tuple(_iteration_entry(e, "rollouts") for e in _list(known, "rollouts")),
            shots=tuple(_object(s, "a shot") for s in _list(known, "shots")),
            test=None if known.get("test") is None else _object(known["test"], "test"),
            oneshot=None if known.get("oneshot") is None else _object(known["oneshot"], "oneshot"),
            other=rest,
        )

    def to_json(self) -> dict[str, Any]:
        """state.json's object: the keys a run of any version wrote, the optional ones once they
        have something to hold."""
        out: dict[str, Any] = {
            **self.other,
            "completed": self.completed,
            "metrics": list(self.metrics),
            "checkpoints": list(self.checkpoints),
            "dataset_rows": self.dataset_rows,
            "best": self.best.to_json(),
        }
        optional = {
            "dataset_sha256": self.dataset_sha256,
            "scores": list(self.scores) or None,
            "rollouts": list(self.rollouts) or None,
            "shots": list(self.shots) or None,
            "test": self.test,
            "oneshot": self.oneshot,
        }
        return out | {k: v for k, v in optional.items() if v is not None}

    @property
    def next_iteration(self) -> int:
        return self.completed + 1

    @property
    def cumulative_queries(self) -> int:
        """The expert's labels in the committed iterations."""
        return sum(row["queries"] for row in self.metrics)

    def checkpoint_of(self, iteration: int) -> FileEntry | None:
        """The weights committed with ``iteration`` (``checkpoints/iter_NNNN.pt``; the latest
        entry of that name), None where there are none."""
        name = f"iter_{iteration:04d}.pt"
        found = [e for e in self.checkpoints if Path(e["file"]).name == name]
        return found[-1] if found else None

    def scores_before(self, iteration: int) -> list[IterationFile]:
        """The score files of the committed iterations before ``iteration``."""
        return [e for e in self.scores if e["iteration"] < iteration]

    def committed_rollouts(self) -> list[IterationFile]:
        """The recorded roll-outs of the committed iterations, in iteration order."""
        return sorted(
            (e for e in self.rollouts if e["iteration"] <= self.completed),
            key=lambda e: e["iteration"],
        )


_FIELDS = [
    "completed",
    "metrics",
    "checkpoints",
    "dataset_rows",
    "dataset_sha256",
    "best",
    "scores",
    "rollouts",
    "shots",
    "test",
    "oneshot",
]


_REQUIRED = ["completed", "metrics", "checkpoints", "dataset_rows", "best"]


def _int(value: object, name: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise ValueError(f"{name} must be an integer, not {value!r}")
    return value


def _optional_int(value: object, name: str) -> int | None:
    return None if value is None else _int(value, name)


def _optional_number(value: object, name: str) -> float | None:
    if value is not None and (not isinstance(value, int | float) or isinstance(value, bool)):
        raise ValueError(f"{name} must be a number, not {value!r}")
    return value


def _optional_str(value: object, name: str) -> str | None:
    if value is not None and not isinstance(value, str):
        raise ValueError(f"{name} must be a string, not {value!r}")
    return value


def _object(value: object, name: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be an object, not {value!r}")
    return value


def _list(known: dict[str, Any], name: str) -> list[Any]:
    value = known.get(name, [])
    if not isinstance(value, list):
        raise ValueError(f"{name} must be a list, not {value!r}")
    return value


def _row(value: object) -> dict[str, Any]:
    row = _object(value, "a metrics row")
    _int(row.get("iteration"), "a metrics row's iteration")
    _int(row.get("queries"), "a metrics row's queries")
    return row


def _entry(value: object, name: str) -> FileEntry:
    entry = _object(value, f"an entry of {name}")
    if not isinstance(entry.get("file"), str) or not isinstance(entry.get("sha256"), str):
        raise ValueError(f"an entry of {name} needs file and sha256 strings, not {entry!r}")
    return cast(FileEntry, entry)


def _iteration_entry(value: object, name: str) -> IterationFile:
    entry = _entry(value, name)
    _int(entry.get("iteration"), f"an entry of {name}'s iteration")
    return cast(IterationFile, entry)
