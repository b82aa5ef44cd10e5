"""A request's parameters and body fields, checked: each bad one is a 4xx naming it."""

from __future__ import annotations

from dadagger.interfaces.remote.access import NAME

MAX_LIMIT = 100  # queries per GET /api/v1/queries
MAX_LABELS = 1000  # labels per POST /api/v1/labels


class BadRequest(Exception):
    """An answer other than 200, as ``{"error": message}``."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


def labels_field(body: dict) -> list:
    if not isinstance(body.get("labels"), list):
        raise BadRequest(
            400, 'expected a JSON object {"labels": [{"id": "...", "action": ...}, ...]}'
        )
    only(body, {"labels", "holder"})
    if not 0 < len(body["labels"]) <= MAX_LABELS:
        raise BadRequest(
            400, f"between 1 and {MAX_LABELS} labels per request, got {len(body['labels'])}"
        )
    return body["labels"]


def only(body: dict, fields: set[str]) -> None:
    if set(body) - fields:
        raise BadRequest(400, f"unknown field(s) {', '.join(sorted(map(str, set(body) - fields)))}")


def holder_param(query: dict[str, list[str]]) -> str | None:
    values = query.get("holder")
    if not values:
        return None
    if not NAME.fullmatch(values[0]):
        raise BadRequest(400, "holder must be 1 to 64 letters, digits, - or _")
    return values[0]


def holder_field(body: dict) -> str:
    holder = body.get("holder")
    if not isinstance(holder, str) or not NAME.fullmatch(holder):
        raise BadRequest(400, "holder must be 1 to 64 letters, digits, - or _")
    return holder


def view_param(query: dict[str, list[str]], views: tuple[str, ...]) -> str:
    view = (query.get("view") or [views[0]])[0]
    if view not in views:
        raise BadRequest(400, f"view must be {' or '.join(views)}, got {view[:20]!r}")
    return view


def int_param(query: dict[str, list[str]], name: str, default: int, low: int, high: int) -> int:
    values = query.get(name)
    if not values:
        return default
    text = values[0]
    if not (text.isascii() and text.isdigit()) or not low <= int(text) <= high:
        raise BadRequest(400, f"{name} must be an integer in {low}..{high}, got {text[:20]!r}")
    return int(text)
