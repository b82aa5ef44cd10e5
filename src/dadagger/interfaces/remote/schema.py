"""The label queue's table (``queries.db``): its columns, those added since the first version
(an older queue gets them on opening), one query as the loop asks it, and the transaction each
change of the queue runs in."""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass

SCHEMA = """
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
# columns added after the first version; a queue of an older version gets them on opening
ADDED = {
    "holder": "TEXT",  # the page (browser tab) or client the live lease belongs to
    "skipped_by": "TEXT",  # the holder that skipped it last: offered to others first
    "skip_until": "REAL NOT NULL DEFAULT 0",  # ... and not to that holder before this time
    "learner_action": "TEXT NOT NULL DEFAULT 'null'",  # JSON: the action the learner took there
    "labeller": "TEXT",  # the name of the token that answered it
    "obs_is_image": "INTEGER NOT NULL DEFAULT 0",  # 1: the last frame is the observation itself
    # JSON list of PNG data URLs of the states after this one, oldest first (older queues: none)
    "frames_after": "TEXT NOT NULL DEFAULT '[]'",
    # the holder (page) that gave the label: a reload of that page may undo it again
    "answered_holder": "TEXT",
}


def create(db: sqlite3.Connection) -> None:
    """The tables, and the columns an older queue lacks."""
    db.executescript(SCHEMA)
    have = {row[1] for row in db.execute("PRAGMA table_info(queries)")}
    for name, kind in ADDED.items():
        if name not in have:
            db.execute(f"ALTER TABLE queries ADD COLUMN {name} {kind}")


@dataclass(frozen=True)
class Query:
    """One state to label; the JSON fields are stored and served as they are. ``frames``: the
    pictures of the states before and of this one (last); ``frames_after``: of those after."""

    position: int
    digest: str
    obs: str
    expert_input: str
    context: str
    frames: str
    learner_action: str = "null"
    obs_is_image: bool = False
    frames_after: str = "[]"

    def id(self, iteration: int) -> str:
        return f"{iteration}-{self.position}-{self.digest[:12]}"


class Transaction:
    """BEGIN IMMEDIATE ... COMMIT, rolled back on an exception (or by ``rollback``)."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db, self.done = db, False

    def __enter__(self) -> Transaction:
        self.db.execute("BEGIN IMMEDIATE")
        return self

    def rollback(self) -> None:
        self.db.execute("ROLLBACK")
        self.done = True

    def __exit__(self, kind, exc, tb) -> None:
        if self.done:
            return
        self.db.execute("COMMIT" if kind is None else "ROLLBACK")
