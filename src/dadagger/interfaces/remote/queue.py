"""The durable queue between the loop and the people who label: one SQLite file in the run dir.

The loop asks a batch (insert-or-verify, keyed by iteration and position), waits until every
query is answered and takes the answers; labellers lease queries and answer them. Each accepted
label is committed (WAL, synchronous=FULL) before the server says so, so nothing accepted is lost.
"""

from __future__ import annotations

import json
import secrets
import sqlite3
import time
from pathlib import Path
from typing import Any

import numpy as np

from dadagger.errors import UserError
from dadagger.interfaces.remote import schema
from dadagger.interfaces.remote.actions import (
    MAX_SECONDS,
    check_action,
    label_problem,
    label_seconds,
    space_json,
)
from dadagger.interfaces.remote.forms import COLUMNS, api_json, clip_json, page_json
from dadagger.interfaces.remote.schema import Query, Transaction
from dadagger.interfaces.remote.similar import BatchFeatures, batch_features, similar_labels

__all__ = ["MAX_SECONDS", "LabelQueue", "Refused", "check_action", "space_json"]

QUEUE_FILE = "queries.db"
# A leased query goes back to the queue this long after its holder was last heard of: a page
# renews its leases every few seconds (heartbeat) and releases them when it closes.
LEASE_SECONDS = 20.0
SKIP_SECONDS = 10.0  # a skipped query goes to others; back to its skipper after this long
# a lease not renewed for this long: its holder is not heard from (a page renews every 2 s), so
# the time it runs out is worth saying; a live holder's lease is renewed on and on
SILENT_SECONDS = 6.0
UNDO_SECONDS = 2.0  # the loop takes a finished batch this long after its last answer: undo window


class Refused(Exception):
    """A request the queue will not carry out; ``status`` is its HTTP status code."""

    def __init__(self, status: int, message: str, problems: list[dict] | None = None) -> None:
        super().__init__(message)
        self.status, self.message, self.problems = status, message, problems or []


class LabelQueue:
    """The queue in ``run_dir/queries.db``; one connection, not shared across threads unlocked."""

    def __init__(self, run_dir: str | Path) -> None:
        self.path = Path(run_dir) / QUEUE_FILE
        self._batch: dict[int, BatchFeatures] = {}
        try:
            self.db = sqlite3.connect(
                self.path, timeout=60, isolation_level=None, check_same_thread=False
            )
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            schema.create(self.db)
        except sqlite3.DatabaseError as exc:
            raise UserError(f"{self.path}: not a dadagger label queue ({exc})") from None

    def close(self) -> None:
        self.db.close()

    def _tx(self):
        return Transaction(self.db)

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
                    "context, frames, frames_after, learner_action, obs_is_image, asked_at) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        q.id(iteration),
                        iteration,
                        q.position,
                        q.digest,
                        q.obs,
                        q.expert_input,
                        q.context,
                        q.frames,
                        q.frames_after,
                        q.learner_action,
                        int(q.obs_is_image),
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
            self._set("taken", iteration)
        return [(json.loads(a), s) for a, s in rows]

    # -- the labellers' side ----------------------------------------------------------------
    def lease(
        self, limit: int, *, context: bool, holder: str | None = None, page: bool = False
    ) -> tuple[list[str], int]:
        """Up to ``limit`` unanswered queries leased to ``holder`` (those it holds already first,
        then free ones, the ones it skipped last) as JSON objects, and how many are unanswered.
        Without a holder each call is a holder of its own. ``page``: the page's form (the state's
        picture once, no pixel array, see :func:`page_json`)."""
        now = time.time()
        holder = holder or "anonymous-" + secrets.token_hex(8)
        with self._tx():
            rows = self.db.execute(
                f"SELECT {COLUMNS} FROM queries WHERE action IS NULL "
                "AND (leased_until <= ? OR holder = ?) "
                "AND NOT (COALESCE(skipped_by = ?, 0) AND skip_until > ?) "
                "ORDER BY COALESCE(holder = ? AND leased_until > ?, 0) DESC, "
                "COALESCE(skipped_by = ?, 0), iteration, position LIMIT ?",
                (now, holder, holder, now, holder, now, holder, limit),
            ).fetchall()
            self.db.executemany(
                "UPDATE queries SET leased_at = CASE WHEN holder = ? AND leased_until > ? "
                "THEN leased_at ELSE ? END, leased_until = ?, holder = ? WHERE id = ?",
                [(holder, now, now, now + LEASE_SECONDS, holder, r[0]) for r in rows],
            )
            remaining = self.db.execute(
                "SELECT COUNT(*) FROM queries WHERE action IS NULL"
            ).fetchone()[0]
        space = json.dumps(self.meta("action_space"))
        if not page:
            return [api_json(row, space, context) for row in rows], int(remaining)
        similar: dict[str, dict] = {}
        for iteration in {row[1] for row in rows}:
            wanted = [row[0] for row in rows if row[1] == iteration]
            answered = self.db.execute(
                "SELECT id, action, labeller FROM queries WHERE iteration = ? "
                "AND action IS NOT NULL ORDER BY answered_at DESC, position DESC",
                (iteration,),
            ).fetchall()
            similar |= similar_labels(self._features(iteration), answered, wanted)
        return [page_json(row, space, context, similar.get(row[0])) for row in rows], int(remaining)

    def labels_of(self, holder: str) -> list[dict]:
        """The labels ``holder`` gave that the loop has not taken, oldest first, each with its
        query in the page's form: a reloaded page's undo stack."""
        rows = self.db.execute(
            f"SELECT {COLUMNS}, action, seconds FROM queries WHERE answered_holder = ? "
            "AND action IS NOT NULL AND NOT consumed ORDER BY answered_at, position",
            (holder,),
        ).fetchall()
        space = json.dumps(self.meta("action_space"))
        return [
            {
                "id": row[0],
                "action": json.loads(row[-2]),
                "seconds": row[-1],
                "query": json.loads(page_json(row[:-2], space, True)),
            }
            for row in rows
        ]

    def _features(self, iteration: int) -> BatchFeatures:
        """The batch's features for :func:`similar_labels`, parsed once (a batch never changes
        once asked); only the latest iteration's are kept."""
        if iteration not in self._batch:
            rows = self.db.execute(
                "SELECT id, expert_input, obs FROM queries WHERE iteration = ?", (iteration,)
            ).fetchall()
            self._batch = {iteration: batch_features(rows)}
        return self._batch[iteration]

    def query(self, qid: str, *, context: bool, clip: bool = False) -> str:
        """One query as the API gives it (leasing nothing): a client's look; ``clip``: only its
        frames, which the page plays on demand (see :func:`clip_json`)."""
        row = self.db.execute(f"SELECT {COLUMNS} FROM queries WHERE id = ?", (qid,)).fetchone()
        if row is None:
            raise Refused(404, f"unknown query id {qid!r}")
        if clip:
            return clip_json(row)
        return api_json(row, json.dumps(self.meta("action_space")), context)

    def heartbeat(self, holder: str) -> int:
        """Renew every lease of ``holder``; how many it holds."""
        now = time.time()
        with self._tx():
            cur = self.db.execute(
                "UPDATE queries SET leased_until = ? WHERE holder = ? AND action IS NULL "
                "AND leased_until > ?",
                (now + LEASE_SECONDS, holder, now),
            )
        return cur.rowcount

    def release(
        self,
        holder: str,
        ids: list[str] | None = None,
        *,
        skipped: bool = False,
        after: float = 0.0,
    ) -> int:
        """Give back the leases of ``holder`` (all, or those of ``ids``), ``after`` seconds (a
        closing page: if it was a reload, the same page takes them back meanwhile); a skipped
        query goes to others first."""
        now = time.time()
        where, args = "holder = ? AND action IS NULL AND leased_until > ?", [holder, now]
        if ids is not None:
            where += f" AND id IN ({', '.join('?' * len(ids))})"
            args += ids
        keep = after > 0
        with self._tx():
            cur = self.db.execute(
                "UPDATE queries SET leased_until = MIN(leased_until, ?), "
                "holder = CASE WHEN ? THEN holder END, "
                f"skipped_by = CASE WHEN ? THEN holder ELSE skipped_by END, "
                f"skip_until = CASE WHEN ? THEN ? ELSE skip_until END WHERE {where}",
                [
                    now + after if keep else 0.0,
                    int(keep),
                    int(skipped),
                    int(skipped),
                    now + SKIP_SECONDS,
                    *args,
                ],
            )
        return cur.rowcount

    def answer(
        self, labels: list[dict], labeller: str | None = None, holder: str | None = None
    ) -> tuple[int, int]:
        """Store every label of a request, or none of them (Refused names each problem);
        (accepted, already): a label equal to the one stored for its id is accepted again, so a
        client may resend a request whose answer it did not get. ``holder``: the page that gave
        them (its reload may undo them)."""
        now = time.time()
        problems: list[dict[str, Any]] = []
        updates: list[tuple[str, float | None, float, str | None, str | None, str]] = []
        seen: set[str] = set()
        already = 0
        space = self.meta("action_space")
        with self._tx() as tx:
            for k, label in enumerate(labels):
                qid = label.get("id") if isinstance(label, dict) else None
                problem, status, stored = label_problem(self.db, space, label, qid, seen)
                if problem is None:
                    assert isinstance(qid, str)  # _label_problem found no problem with it
                    try:
                        action = check_action(space, label["action"])
                        seconds = label_seconds(label, self.db, qid, now)
                    except ValueError as exc:
                        problem, status = str(exc), 400
                    else:
                        seen.add(qid)
                        if stored is None:
                            updates.append(
                                (json.dumps(action), seconds, now, labeller, holder, qid)
                            )
                            continue
                        if json.loads(stored) == action:
                            already += 1
                            continue
                        problem, status = "already answered, with another label", 409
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
                "UPDATE queries SET action = ?, seconds = ?, answered_at = ?, labeller = ?, "
                "answered_holder = ?, holder = NULL, leased_until = 0 WHERE id = ?",
                updates,
            )
        return len(updates), already

    def retract(self, qid: str, holder: str | None = None) -> None:
        """Undo an answer the loop has not taken yet; the query is leased to the undoer."""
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
                "labeller = NULL, answered_holder = NULL, leased_at = ?, leased_until = ?, "
                "holder = ? WHERE id = ?",
                (now, now + LEASE_SECONDS, holder or "anonymous-" + secrets.token_hex(8), qid),
            )

    def status(self, holder: str | None = None) -> dict:
        """The current batch (the latest iteration asked): its size, labelled and remaining
        (leased ones included), who holds the leases (and which of them went silent), what
        ``holder`` skipped, and the loop's state."""
        now = time.time()
        iteration = self.meta("iteration")
        asked, labelled, leased, mine, free_at = self.db.execute(
            "SELECT COUNT(*), COALESCE(SUM(action IS NOT NULL), 0), "
            "COALESCE(SUM(action IS NULL AND leased_until > ?), 0), "
            "COALESCE(SUM(action IS NULL AND leased_until > ? AND holder = ?), 0), "
            "MIN(CASE WHEN action IS NULL AND leased_until > ? AND holder IS NOT ? "
            "THEN leased_until END) FROM queries WHERE iteration = ?",
            (now, now, holder, now, holder, iteration),
        ).fetchone()
        # another holder's lease not renewed for SILENT_SECONDS: its holder may be gone
        heard = now + LEASE_SECONDS - SILENT_SECONDS
        silent, silent_at, skipped, back_at = self.db.execute(
            "SELECT COALESCE(SUM(leased_until > ? AND holder IS NOT ? AND leased_until < ?), 0), "
            "MIN(CASE WHEN leased_until > ? AND holder IS NOT ? AND leased_until < ? "
            "THEN leased_until END), "
            "COALESCE(SUM(leased_until <= ? AND skipped_by = ? AND skip_until > ?), 0), "
            "MIN(CASE WHEN leased_until <= ? AND skipped_by = ? AND skip_until > ? "
            "THEN skip_until END) FROM queries WHERE iteration = ? AND action IS NULL",
            (now, holder, heard) * 2 + (now, holder, now) * 2 + (iteration,),
        ).fetchone()
        total, remaining = self.db.execute(
            "SELECT COALESCE(SUM(action IS NOT NULL), 0), COALESCE(SUM(action IS NULL), 0) "
            "FROM queries"
        ).fetchone()
        seen = self.meta("loop_seen")
        return {
            "iteration": iteration,
            "asked": asked,
            "labelled": labelled,
            "remaining": asked - labelled,
            "leased": leased,
            "held_by_you": mine,
            "held_by_others": leased - mine,
            "free_in": None if free_at is None else round(max(0.0, free_at - now), 1),
            "held_by_others_silent": silent,
            "silent_free_in": None if silent_at is None else round(max(0.0, silent_at - now), 1),
            "skipped_by_you": skipped,
            "back_in": None if back_at is None else round(max(0.0, back_at - now), 1),
            "taken": self.meta("taken"),
            "labelled_total": total,
            "remaining_total": remaining,
            "loop_seen": None if seen is None else round(max(0.0, now - seen), 1),
            "loop_closed": bool(self.meta("loop_closed")),
            "lease_seconds": LEASE_SECONDS,
        }

    def labellers(self) -> list[dict]:
        """Labels and median seconds per labeller (None: the run's own token or an older
        version), over every answered query."""
        rows = self.db.execute(
            "SELECT labeller, seconds FROM queries WHERE action IS NOT NULL"
        ).fetchall()
        by: dict[str | None, list[float]] = {}
        for name, seconds in rows:
            by.setdefault(name, []).append(np.nan if seconds is None else seconds)
        return [
            {
                "labeller": name,
                "labels": len(s),
                "median_seconds": None if np.all(np.isnan(s)) else round(float(np.nanmedian(s)), 2),
            }
            for name, s in sorted(by.items(), key=lambda kv: (kv[0] is None, kv[0] or ""))
        ]

    def loop_seen(self, *, closed: bool = False) -> None:
        """The loop is alive (called by its heartbeat thread), or ``closed``."""
        with self._tx():
            self._set("loop_seen", time.time())
            self._set("loop_closed", closed)

    def set_meta(self, key: str, value: object) -> None:
        with self._tx():
            self._set(key, value)

    def _set(self, key: str, value: object) -> None:
        self.db.execute(
            "INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, json.dumps(value))
        )
