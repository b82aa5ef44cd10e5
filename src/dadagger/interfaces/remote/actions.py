"""The action space as the API describes it, and the checks every label passes before it is
stored (the loop sees exactly the value stored): its action, its fields, its seconds."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np

from dadagger.errors import UserError

MAX_SECONDS = 86_400.0  # the largest per-label time a client may report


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
            raise ValueError(f"expected an integer action, got {short_json(action)}")
        low = space.get("start", 0)
        if not low <= action < low + space["n"]:
            raise ValueError(f"action {action} outside {low}..{low + space['n'] - 1}")
        return int(action)
    shape = tuple(space["shape"])
    if not _is_array_of_numbers(action, shape):
        raise ValueError(f"expected numbers of shape {list(shape)}, got {short_json(action)}")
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


def short_json(value: object) -> str:
    text = json.dumps(value)
    return text if len(text) <= 80 else text[:77] + "..."


def label_problem(
    db, space: dict | None, label: object, qid: object, seen: set
) -> tuple[str | None, int, str | None]:
    """(problem or None, its status, the stored label's JSON or None)."""
    if not isinstance(label, dict) or not isinstance(qid, str) or "action" not in label:
        return 'expected {"id": "...", "action": ...}', 400, None
    if set(label) - {"id", "action", "seconds"}:
        return (
            f"unknown field(s) {', '.join(sorted(set(label) - {'id', 'action', 'seconds'}))}",
            400,
            None,
        )
    if qid in seen:
        return "the same id twice in one request", 400, None
    row = db.execute("SELECT action FROM queries WHERE id = ?", (qid,)).fetchone()
    if row is None or space is None:
        return "unknown query id", 404, None
    return None, 200, row[0]


def label_seconds(label: dict, db, qid: str, now: float) -> float | None:
    """The seconds a labeller spent: as reported by the client, else since the lease."""
    if "seconds" in label:
        s = label["seconds"]
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0 <= s <= MAX_SECONDS:
            raise ValueError(
                f"seconds must be a number in [0, {MAX_SECONDS:g}], got {short_json(s)}"
            )
        return float(s)
    leased_at = db.execute("SELECT leased_at FROM queries WHERE id = ?", (qid,)).fetchone()[0]
    return None if leased_at is None else now - leased_at
