"""The durable queue between the loop and the people who label: one SQLite file in the run dir.

The loop asks a batch (insert-or-verify, keyed by iteration and position), waits until every
query is answered and takes the answers; labellers lease queries and answer them. Each accepted
label is committed (WAL, synchronous=FULL) before the server says so, so nothing accepted is lost.
"""

from __future__ import annotations

import json
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dadagger.errors import UserError

QUEUE_FILE = "queries.db"
LEASE_SECONDS = 300.0  # a leased query goes back to the queue after this long without an answer
UNDO_SECONDS = 2.0  # the loop takes a finished batch this long after its last answer: undo window
MAX_SECONDS = 86_400.0  # the largest per-label time a client may report

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS queries (
    id TEXT PRIMARY KEY,
    iteration INTEGER NOT NULL,
    position INTEGER NOT NULL,
    digest TEXT NOT NULL,
    obs TEXT NOT NULL,            -- JSON
    expert_input TEXT NOT NULL,   -- JSON (null when the env gives none)
    context TEXT NOT NULL,        -- JSON list: the observations just before, oldest first
    frames TEXT NOT NULL,         -- JSON list of PNG data URLs, the last one this state's
    asked_at REAL NOT NULL,
    leased_at REAL,
    leased_until REAL NOT NULL DEFAULT 0,
    action TEXT,                  -- JSON of the accepted label; NULL while outstanding
    seconds REAL,
    answered_at REAL,
    consumed INTEGER NOT NULL DEFAULT 0,  -- 1 once the loop took it: no undo after that
    UNIQUE (iteration, position)
);
"""


class Refused(Exception):
    """A request the queue will not carry out; ``status`` is its HTTP status code."""

    def __init__(self, status: int, message: str, problems: list[dict] | None = None) -> None:
        super().__init__(message)
        self.status, self.message, self.problems = status, message, problems or []


@dataclass(frozen=True)
class Query:
    """One state to label; the JSON fields are stored and served as they are."""

    position: int
    digest: str
    obs: str
    expert_input: str
    context: str
    frames: str

    def id(self, iteration: int) -> str:
        return f"{iteration}-{self.position}-{self.digest[:12]}"


def space_json(space: gym.spaces.Space) -> dict:
    """The action space as the API describes it."""
    if isinstance(space, gym.spaces.Discrete):
        return {
            "type": "discrete",
            "n": int(space.n),
            **({"start": int(space.start)} if space.start else {}),
        }
    if isinstance(space, gym.spaces.Box):
        return {
            "type": "box",
            "shape": list(space.shape),
            "dtype": str(space.dtype),
            "low": np.asarray(space.low, np.float64).tolist(),
            "high": np.asarray(space.high, np.float64).tolist(),
        }
    raise UserError(f"--expert remote: action space {space} is neither Box nor Discrete")


def check_action(space: dict, action: object) -> object:
    """The label as stored, or ValueError saying what is wrong with it."""
    if space["type"] == "discrete":
        if isinstance(action, list) and len(action) == 1:
            action = action[0]
        if (
            isinstance(action, bool)
            or not isinstance(action, (int, float))
            or (isinstance(action, float) and not action.is_integer())
        ):  # NaN and inf too
            raise ValueError(f"expected an integer action, got {_short(action)}")
        low = space.get("start", 0)
        if not low <= action < low + space["n"]:
            raise ValueError(f"action {action} outside {low}..{low + space['n'] - 1}")
        return int(action)
    shape = tuple(space["shape"])
    if not _is_array_of_numbers(action, shape):
        raise ValueError(f"expected numbers of shape {list(shape)}, got {_short(action)}")
    try:
        arr = np.array(action, dtype=np.float64)
    except OverflowError:
        raise ValueError("action has a value too large for a float") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError("action has a NaN or infinite value")
    cast = arr.astype(space["dtype"])  # the stored value is the one the loop will see
    low, high = np.array(space["low"]).reshape(shape), np.array(space["high"]).reshape(shape)
    if np.any(cast < low) or np.any(cast > high):
        raise ValueError(f"action {arr.tolist()} outside the box [{space['low']}, {space['high']}]")
    return arr.tolist()


def _is_array_of_numbers(value: object, shape: tuple[int, ...]) -> bool:
    if not shape:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return (
        isinstance(value, list)
        and len(value) == shape[0]
        and all(_is_array_of_numbers(v, shape[1:]) for v in value)
    )


def _short(value: object) -> str:
    text = json.dumps(value)
    return text if len(text) <= 80 else text[:77] + "..."


class LabelQueue:
    """The queue in ``run_dir/queries.db``; one connection, not shared across threads unlocked."""

    def __init__(self, run_dir: str | Path) -> None:
        self.path = Path(run_dir) / QUEUE_FILE
        try:
            self.db = sqlite3.connect(
                self.path, timeout=60, isolation_level=None, check_same_thread=False
            )
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            self.db.executescript(_SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise UserError(f"{self.path}: not a dadagger label queue ({exc})") from None

    def close(self) -> None:
        self.db.close()

    def _tx(self):
        return _Transaction(self.db)

    def meta(self, key: str) -> Any:  # a JSON value
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    # -- the loop's side --------------------------------------------------------------------
    def bind(self, run: dict, action_space: dict) -> None:
        """Tie the queue to one run's config; a queue of another run is refused."""
        with self._tx():
            saved = self.meta("run")
            if saved is not None and saved != run:
                diff = sorted(k for k in set(saved) | set(run) if saved.get(k) != run.get(k))
                raise UserError(
                    f"{self.path}: holds the queries of a run with another config "
                    f"(differs in {', '.join(diff)}); use another run directory"
                )
            self._set("run", run)
            self._set("action_space", action_space)

    def ask(self, iteration: int, queries: list[Query]) -> None:
        """Enqueue a batch; queries asked before (a resumed loop) stay as they are, answers kept."""
        now = time.time()
        with self._tx():
            known = dict(
                self.db.execute(
                    "SELECT position, digest FROM queries WHERE iteration = ?", (iteration,)
                )
            )
            if known and set(known) != {q.position for q in queries}:
                raise UserError(
                    f"{self.path}: iteration {iteration} was asked {len(known)} states before, "
                    f"now {len(queries)}: the run is not the one that asked them"
                )
            for q in queries:
                if q.position in known:
                    if known[q.position] != q.digest:
                        raise UserError(
                            f"{self.path}: query {q.position} of iteration {iteration} "
                            "differs from the state asked before (the code or environment "
                            "changed?); refusing to ask again"
                        )
                    continue
                self.db.execute(
                    "INSERT INTO queries (id, iteration, position, digest, obs, expert_input, "
                    "context, frames, asked_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        q.id(iteration),
                        iteration,
                        q.position,
                        q.digest,
                        q.obs,
                        q.expert_input,
                        q.context,
                        q.frames,
                        now,
                    ),
                )
            self._set("iteration", iteration)

    def outstanding(self, iteration: int) -> tuple[int, float]:
        """(unanswered queries of ``iteration``, time of its latest answer or 0)."""
        n, last = self.db.execute(
            "SELECT SUM(action IS NULL), MAX(answered_at) FROM queries WHERE iteration = ?",
            (iteration,),
        ).fetchone()
        return int(n or 0), float(last or 0.0)

    def take(self, iteration: int) -> list[tuple[object, float | None]]:
        """The answers of a finished batch, by position; from now on they cannot be undone."""
        with self._tx():
            rows = self.db.execute(
                "SELECT action, seconds FROM queries WHERE iteration = ? ORDER BY position",
                (iteration,),
            ).fetchall()
            if any(a is None for a, _ in rows):
                raise RuntimeError(
                    f"iteration {iteration}: taking a batch that is not fully answered"
                )
            self.db.execute("UPDATE queries SET consumed = 1 WHERE iteration = ?", (iteration,))
        return [(json.loads(a), s) for a, s in rows]

    # -- the labellers' side ----------------------------------------------------------------
    def lease(self, limit: int, *, context: bool) -> tuple[list[str], int]:
        """Up to ``limit`` unanswered, unleased queries as JSON objects (leased now), and how
        many are unanswered in all."""
        now = time.time()
        with self._tx():
            rows = self.db.execute(
                "SELECT id, obs, expert_input, context, frames FROM queries WHERE action IS NULL "
                "AND leased_until <= ? ORDER BY iteration, position LIMIT ?",
                (now, limit),
            ).fetchall()
            self.db.executemany(
                "UPDATE queries SET leased_at = ?, leased_until = ? WHERE id = ?",
                [(now, now + LEASE_SECONDS, r[0]) for r in rows],
            )
            remaining = self.db.execute(
                "SELECT COUNT(*) FROM queries WHERE action IS NULL"
            ).fetchone()[0]
        space = json.dumps(self.meta("action_space"))
        out = []
        for qid, obs, exp_in, ctx, frames in rows:
            extra = f', "context": {ctx}, "frames": {frames}' if context else ""
            out.append(
                f'{{"id": {json.dumps(qid)}, "obs": {obs}, "expert_input": {exp_in}, '
                f'"action_space": {space}{extra}}}'
            )
        return out, int(remaining)

    def answer(self, labels: list[dict]) -> int:
        """Store every label of a request, or none of them (Refused names each problem)."""
        now = time.time()
        problems: list[dict[str, Any]] = []
        updates: list[tuple[str, float | None, float, str]] = []
        seen: set[str] = set()
        space = self.meta("action_space")
        with self._tx() as tx:
            for k, label in enumerate(labels):
                qid = label.get("id") if isinstance(label, dict) else None
                problem, status = _label_problem(self.db, space, label, qid, seen)
                if problem is None:
                    assert isinstance(qid, str)  # _label_problem found no problem with it
                    try:
                        action = check_action(space, label["action"])
                        seconds = _seconds(label, self.db, qid, now)
                    except ValueError as exc:
                        problem, status = str(exc), 400
                    else:
                        seen.add(qid)
                        updates.append((json.dumps(action), seconds, now, qid))
                        continue
                problems.append(
                    {
                        "index": k,
                        "id": qid if isinstance(qid, str) else None,
                        "status": status,
                        "problem": problem,
                    }
                )
            if problems:
                tx.rollback()
                first = problems[0]
                where = f"label {first['index']}" + (
                    f" (id {first['id']!r})" if first["id"] else ""
                )
                raise Refused(
                    first["status"],
                    f"{where}: {first['problem']}; nothing of this request was stored",
                    problems,
                )
            self.db.executemany(
                "UPDATE queries SET action = ?, seconds = ?, answered_at = ? WHERE id = ?", updates
            )
        return len(updates)

    def retract(self, qid: str) -> None:
        """Undo an answer the loop has not taken yet; the query stays leased to the undoer."""
        now = time.time()
        with self._tx():
            row = self.db.execute(
                "SELECT action, consumed FROM queries WHERE id = ?", (qid,)
            ).fetchone()
            if row is None:
                raise Refused(404, f"unknown query id {qid!r}")
            if row[0] is None:
                raise Refused(409, f"query {qid!r} has no label to undo")
            if row[1]:
                raise Refused(
                    409, f"query {qid!r}: its label is already in the dataset; it cannot be undone"
                )
            self.db.execute(
                "UPDATE queries SET action = NULL, seconds = NULL, answered_at = NULL, "
                "leased_at = ?, leased_until = ? WHERE id = ?",
                (now, now + LEASE_SECONDS, qid),
            )

    def status(self) -> dict:
        now = time.time()
        labelled, remaining, leased = self.db.execute(
            "SELECT COALESCE(SUM(action IS NOT NULL), 0), COALESCE(SUM(action IS NULL), 0), "
            "COALESCE(SUM(action IS NULL AND leased_until > ?), 0) FROM queries",
            (now,),
        ).fetchone()
        return {
            "iteration": self.meta("iteration"),
            "labelled": labelled,
            "remaining": remaining,
            "leased": leased,
            "lease_seconds": LEASE_SECONDS,
        }

    def _set(self, key: str, value: object) -> None:
        self.db.execute(
            "INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, json.dumps(value))
        )


def _label_problem(
    db, space: dict | None, label: object, qid: object, seen: set
) -> tuple[str | None, int]:
    if not isinstance(label, dict) or not isinstance(qid, str) or "action" not in label:
        return 'expected {"id": "...", "action": ...}', 400
    if set(label) - {"id", "action", "seconds"}:
        return (
            f"unknown field(s) {', '.join(sorted(set(label) - {'id', 'action', 'seconds'}))}",
            400,
        )
    if qid in seen:
        return "the same id twice in one request", 400
    row = db.execute("SELECT action FROM queries WHERE id = ?", (qid,)).fetchone()
    if row is None or space is None:
        return "unknown query id", 404
    if row[0] is not None:
        return "already answered", 409
    return None, 200


def _seconds(label: dict, db, qid: str, now: float) -> float | None:
    """The seconds a labeller spent: as reported by the client, else since the lease."""
    if "seconds" in label:
        s = label["seconds"]
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0 <= s <= MAX_SECONDS:
            raise ValueError(f"seconds must be a number in [0, {MAX_SECONDS:g}], got {_short(s)}")
        return float(s)
    leased_at = db.execute("SELECT leased_at FROM queries WHERE id = ?", (qid,)).fetchone()[0]
    return None if leased_at is None else now - leased_at


class _Transaction:
    """BEGIN IMMEDIATE ... COMMIT, rolled back on an exception (or by ``rollback``)."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db, self.done = db, False

    def __enter__(self) -> _Transaction:
        self.db.execute("BEGIN IMMEDIATE")
        return self

    def rollback(self) -> None:
        self.db.execute("ROLLBACK")
        self.done = True

    def __exit__(self, kind, exc, tb) -> None:
        if self.done:
            return
        self.db.execute("COMMIT" if kind is None else "ROLLBACK")
