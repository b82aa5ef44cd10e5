"""``dadagger serve RUN_DIR``: the labelling page and the JSON API over a run's label queue.

Stdlib only (ThreadingHTTPServer). Every request needs the token; routes are fixed, so nothing
outside the run directory is read or written; a bad request gets a 4xx and the server goes on.
"""

from __future__ import annotations

import hmac
import json
import os
import re
import secrets
import ssl
import sys
import threading
import traceback
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, unquote, urlsplit

from dadagger.atomic import atomic_write_bytes
from dadagger.errors import UserError
from dadagger.remote.queue import QUEUE_FILE, LabelQueue, Refused
from dadagger.runstate import RunState

SERVE_FILE = "serve.json"
LABELLERS_FILE = "labellers.json"  # {name: token}, mode 0600; a name removed is revoked at once
TASK_FILE = "labelling.json"  # the user's words for the page, over the env's (see task())
MAX_BODY = 1 << 20  # bytes of a request body
MAX_LIMIT = 100  # queries per GET /api/v1/queries
MAX_LABELS = 1000  # labels per POST /api/v1/labels
_PAGE_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
        "img-src data:; connect-src 'self'; base-uri 'none'; form-action 'none'; "
        "frame-ancestors 'none'"
    ),
    "Referrer-Policy": "no-referrer",  # the page's address holds the token
}
_HOLDER = re.compile(r"[A-Za-z0-9_-]{1,64}")


class LabelServer(ThreadingHTTPServer):
    """The HTTP server of one run directory's queue."""

    daemon_threads = True

    def __init__(
        self,
        run_dir: str | Path,
        host: str,
        port: int,
        token: str,
        tls: ssl.SSLContext | None = None,
    ) -> None:
        self.run_dir, self.token, self.tls = Path(run_dir), token, tls
        self.queue = LabelQueue(self.run_dir)
        self.lock = threading.Lock()  # one SQLite connection, one request at a time on it
        self.page = resources.files("dadagger.remote").joinpath("page.html").read_bytes()
        super().__init__((host, port), _Handler)
        if tls is not None:
            self.socket = tls.wrap_socket(self.socket, server_side=True)

    def url_for(self, token: str) -> str:
        host, port = self.server_address[:2]
        if isinstance(host, bytes | bytearray):  # typeshed allows it; an AF_INET server has str
            host = host.decode()
        return f"{'https' if self.tls else 'http'}://{host}:{port}/?token={token}"

    @property
    def url(self) -> str:
        return self.url_for(self.token)

    def labeller_of(self, given: str) -> str | bool | None:
        """The labeller a token belongs to (None: the run's own token); False: no one's. The
        labellers' file is read on each request, so that a revocation holds at once."""
        if hmac.compare_digest(given.encode("utf-8", "replace"), self.token.encode()):
            return None
        found: str | bool | None = False
        for name, token in read_labellers(self.run_dir).items():
            if hmac.compare_digest(given.encode("utf-8", "replace"), token.encode()):
                found = name
        return found

    def server_close(self) -> None:
        super().server_close()
        # a request thread (daemon) may still be on the connection: closing SQLite under a running
        # statement crashes the process (seen: a segfault in lease), so wait for it
        with self.lock:
            self.queue.close()


def open_server(
    run_dir: str | Path,
    host: str = "127.0.0.1",
    port: int = 8765,
    *,
    new_token: bool = False,
    certfile: str | Path | None = None,
    keyfile: str | Path | None = None,
) -> LabelServer:
    """Bind the server and write ``RUN_DIR/serve.json`` (mode 0600) with its URL and token; the
    token of an earlier serve.json is kept (labellers go on after a restart) unless
    ``new_token``. With ``certfile`` (and ``keyfile`` unless the cert file holds the key) it
    serves HTTPS."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    token = None if new_token else _saved_token(run_dir)
    tls = None
    if certfile is not None:
        tls = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        try:
            tls.load_cert_chain(certfile, keyfile)
        except (OSError, ssl.SSLError) as exc:
            raise UserError(f"dadagger serve: cannot load --certfile/--keyfile ({exc})") from None
    elif keyfile is not None:
        raise UserError("dadagger serve: --keyfile needs --certfile")
    try:
        server = LabelServer(run_dir, host, port, token or secrets.token_urlsafe(32), tls)
    except OSError as exc:
        raise UserError(
            f"dadagger serve: cannot listen on {host}:{port} ({exc.strerror or exc})"
        ) from None
    info = {
        "url": server.url,
        "host": server.server_address[0],
        "port": server.server_address[1],
        "token": server.token,
        "pid": os.getpid(),
    }
    _write_private(run_dir / SERVE_FILE, json.dumps(info, indent=2) + "\n")
    return server


def serve(
    run_dir: str | Path,
    host: str = "127.0.0.1",
    port: int = 8765,
    *,
    new_token: bool = False,
    labellers: list[str] | None = None,
    certfile: str | Path | None = None,
    keyfile: str | Path | None = None,
) -> None:
    """Serve until interrupted; each name of ``labellers`` gets its own token (kept across
    restarts) and its own address."""
    labellers = labellers or []
    tokens = add_labellers(run_dir, labellers)
    server = open_server(
        run_dir, host, port, new_token=new_token, certfile=certfile, keyfile=keyfile
    )
    if host not in ("127.0.0.1", "localhost", "::1") and server.tls is None:
        print(
            "warning: serving on the network without TLS: the token travels in clear text "
            "(--certfile/--keyfile)",
            file=sys.stderr,
        )
    for name in labellers:
        print(f"labeller {name}: {server.url_for(tokens[name])}")
    print(
        f"labelling page: {server.url}\n"
        f"token and URL in {Path(run_dir) / SERVE_FILE}; Ctrl-C stops",
        flush=True,
    )
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()


def _saved_token(run_dir: Path) -> str | None:
    try:
        token = json.loads((run_dir / SERVE_FILE).read_text()).get("token")
    except (OSError, ValueError, AttributeError):
        return None
    return token if isinstance(token, str) and len(token) >= 32 else None


def read_labellers(run_dir: str | Path) -> dict[str, str]:
    """``RUN_DIR/labellers.json``: {name: token}; empty when there is none."""
    try:
        found = json.loads((Path(run_dir) / LABELLERS_FILE).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(found, dict):
        return {}
    return {k: v for k, v in found.items() if isinstance(v, str) and len(v) >= 32}


def add_labellers(run_dir: str | Path, names: list[str]) -> dict[str, str]:
    """Give each new name of ``names`` a token (names known keep theirs); all tokens."""
    for name in names:
        if not _HOLDER.fullmatch(name):
            raise UserError(f"--labeller {name!r}: letters, digits, - and _ only (1 to 64)")
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    tokens = read_labellers(run_dir)
    new = {name: secrets.token_urlsafe(32) for name in names if name not in tokens}
    if new:
        tokens |= new
        _write_private(run_dir / LABELLERS_FILE, json.dumps(tokens, indent=2) + "\n")
    return tokens


def revoke_labellers(run_dir: str | Path, names: list[str]) -> list[str]:
    """Remove ``names``' tokens (a running server refuses them from its next request); the
    names that were not there."""
    tokens = read_labellers(run_dir)
    unknown = [name for name in names if name not in tokens]
    for name in names:
        tokens.pop(name, None)
    _write_private(Path(run_dir) / LABELLERS_FILE, json.dumps(tokens, indent=2) + "\n")
    return unknown


def labeller_report(run_dir: str | Path) -> str:
    """Labels and median seconds per labeller, as a small table."""
    if not (Path(run_dir) / QUEUE_FILE).exists():
        raise UserError(f"{run_dir}: no {QUEUE_FILE} (not a --expert remote run)")
    queue = LabelQueue(run_dir)
    try:
        rows = queue.labellers()
    finally:
        queue.close()
    lines = [f"{'labeller':24} {'labels':>7} {'median s':>9}"]
    for row in rows:
        median = "-" if row["median_seconds"] is None else f"{row['median_seconds']:.2f}"
        lines.append(f"{row['labeller'] or '(run token)':24} {row['labels']:>7} {median:>9}")
    return "\n".join(lines)


def task(run_dir: Path, from_env: object) -> dict:
    """What the page says about the task: the env's description (written by the loop) with the
    user's ``RUN_DIR/labelling.json`` over it, key by key; a bad file is named, not fatal."""
    out = dict(from_env) if isinstance(from_env, dict) else {}
    path = run_dir / TASK_FILE
    if path.exists():
        try:
            user = json.loads(path.read_text())
            if not isinstance(user, dict):
                raise ValueError("expected a JSON object")
            out |= user
        except (OSError, ValueError) as exc:
            out["problem"] = f"{TASK_FILE}: {exc}"
    return out


def run_finished(run_dir: Path) -> bool:
    """Whether state.json records the config's last iteration."""
    completed = RunState.completed_in(run_dir)
    try:
        iterations = json.loads((run_dir / "config.json").read_text())["iterations"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return completed >= 0 and isinstance(iterations, int) and completed >= iterations


def _write_private(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode(), mode=0o600)


class _Error(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


class _Handler(BaseHTTPRequestHandler):
    server: LabelServer
    server_version = "dadagger-serve"
    sys_version = ""
    timeout = 30  # seconds a client may take to send its request
    labeller: str | None = None

    def __getattr__(self, name: str):
        # every method (PATCH, OPTIONS, HEAD, ...) gets the token check, then the route's 405
        if name.startswith("do_") and name[3:].isalpha() and name[3:].isupper():
            return lambda: self._handle(name[3:])
        raise AttributeError(name)

    def log_message(self, format: str, *args: object) -> None:
        pass  # requests carry the token in their address: no access log

    def _handle(self, method: str) -> None:
        try:
            url = urlsplit(self.path)
            try:
                query = parse_qs(url.query, max_num_fields=10)
            except ValueError:
                raise _Error(400, "too many query parameters") from None
            self._authorise(query)
            self._route(method, url.path, query)
        except _Error as exc:
            self._json(exc.status, {"error": exc.message})
        except Refused as exc:
            self._json(exc.status, {"error": exc.message, "problems": exc.problems})
        except (ConnectionError, TimeoutError):
            self.close_connection = True
        except Exception:
            traceback.print_exc(file=sys.stderr)
            self._json(500, {"error": "internal error (see the server's output)"})

    def _authorise(self, query: dict[str, list[str]]) -> None:
        header = self.headers.get("Authorization", "")
        given = header[7:] if header[:7].lower() == "bearer " else (query.get("token") or [""])[0]
        labeller = self.server.labeller_of(given)
        if labeller is False:
            raise _Error(
                401, "missing or wrong token: send 'Authorization: Bearer TOKEN' (see serve.json)"
            )
        self.labeller = labeller if isinstance(labeller, str) else None

    def _route(self, method: str, path: str, query: dict[str, list[str]]) -> None:
        queue, lock = self.server.queue, self.server.lock
        for prefix, allowed in (("/api/v1/labels/", "DELETE"), ("/api/v1/queries/", "GET")):
            if path.startswith(prefix):
                if method != allowed:
                    raise _Error(405, f"{method} {path}: use {allowed}")
                qid = unquote(path[len(prefix) :])
                with lock:
                    if allowed == "GET":
                        context = bool(_int_param(query, "context", 0, 0, 1))
                        clip = _view(query, ("api", "clip")) == "clip"
                        one = queue.query(qid, context=context, clip=clip)
                        return self._send(200, one.encode())
                    queue.retract(qid, _holder(query))
                return self._json(200, {"retracted": 1})
        routes = {
            "/": "GET",
            "/index.html": "GET",
            "/api/v1/queries": "GET",
            "/api/v1/labels": "POST",
            "/api/v1/status": "GET",
            "/api/v1/task": "GET",
            "/api/v1/labellers": "GET",
            "/api/v1/heartbeat": "POST",
            "/api/v1/release": "POST",
        }
        if path not in routes:
            raise _Error(404, f"no route {path}")
        if method != routes[path]:
            raise _Error(405, f"{method} {path}: use {routes[path]}")
        if path in ("/", "/index.html"):
            return self._send(200, self.server.page, "text/html; charset=utf-8", _PAGE_HEADERS)
        if path == "/api/v1/status":
            with lock:
                return self._json(200, self._status(_holder(query)))
        if path == "/api/v1/task":
            with lock:
                from_env = queue.meta("task")
            return self._json(200, task(self.server.run_dir, from_env))
        if path == "/api/v1/labellers":
            with lock:
                return self._json(200, {"labellers": queue.labellers()})
        if path == "/api/v1/queries":
            limit = _int_param(query, "limit", 10, 1, MAX_LIMIT)
            with_context = _int_param(query, "context", 0, 0, 1)
            view = _view(query, ("api", "page"))
            with lock:
                items, remaining = queue.lease(
                    limit, context=bool(with_context), holder=_holder(query), page=view == "page"
                )
            listing = '{"queries": [' + ", ".join(items) + f'], "remaining": {remaining}}}'
            return self._send(200, listing.encode())
        body = self._body()
        if path == "/api/v1/labels":
            labels = _labels(body)
            with lock:
                accepted, already = queue.answer(labels, self.labeller)
            return self._json(200, {"accepted": accepted, "already": already})
        holder = _field_holder(body)
        if path == "/api/v1/heartbeat":
            _only(body, {"holder"})
            with lock:
                queue.heartbeat(holder)
                return self._json(200, self._status(holder))
        _only(body, {"holder", "ids", "skipped", "after_seconds"})
        ids = body.get("ids")
        if ids is not None and not (
            isinstance(ids, list) and len(ids) <= MAX_LIMIT and all(isinstance(i, str) for i in ids)
        ):
            raise _Error(400, f"ids must be a list of at most {MAX_LIMIT} query ids")
        skipped = body.get("skipped", False)
        if not isinstance(skipped, bool):
            raise _Error(400, "skipped must be true or false")
        after = body.get("after_seconds", 0)
        if isinstance(after, bool) or not isinstance(after, int | float) or not 0 <= after <= 10:
            raise _Error(400, "after_seconds must be a number in [0, 10]")
        with lock:
            released = queue.release(holder, ids, skipped=skipped, after=float(after))
        self._json(200, {"released": released})

    def _status(self, holder: str | None) -> dict:
        status = self.server.queue.status(holder)
        status["finished"] = run_finished(self.server.run_dir)
        status["labeller"] = self.labeller
        return status

    def _body(self) -> dict:
        length = self.headers.get("Content-Length")
        if length is None or not length.isdigit():
            raise _Error(411, "a Content-Length header is required")
        if int(length) > MAX_BODY:
            self.close_connection = True
            raise _Error(413, f"request body over {MAX_BODY} bytes")
        raw = self.rfile.read(int(length))
        try:
            body = json.loads(raw.decode("utf-8"))
        except ValueError as exc:
            if "integer string conversion" in str(exc):  # Python's guard on huge integers
                raise _Error(400, "body has an integer of over 4300 digits") from None
            raise _Error(400, f"body is not JSON: {str(exc)[:200]}") from None
        except RecursionError:
            raise _Error(400, "body is not JSON (or nested too deeply)") from None
        if not isinstance(body, dict):
            raise _Error(400, "expected a JSON object")
        return body

    def _json(self, status: int, obj: object) -> None:
        self._send(status, json.dumps(obj).encode())

    def _send(
        self,
        status: int,
        body: bytes,
        content_type: str = "application/json",
        headers: dict[str, str] | None = None,
    ) -> None:
        try:
            self.send_response(status)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            for key, value in (headers or {}).items():
                self.send_header(key, value)
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(body)
        except (ConnectionError, TimeoutError):
            self.close_connection = True


def _labels(body: dict) -> list:
    if not isinstance(body.get("labels"), list):
        raise _Error(400, 'expected a JSON object {"labels": [{"id": "...", "action": ...}, ...]}')
    _only(body, {"labels"})
    if not 0 < len(body["labels"]) <= MAX_LABELS:
        raise _Error(
            400, f"between 1 and {MAX_LABELS} labels per request, got {len(body['labels'])}"
        )
    return body["labels"]


def _only(body: dict, fields: set[str]) -> None:
    if set(body) - fields:
        raise _Error(400, f"unknown field(s) {', '.join(sorted(map(str, set(body) - fields)))}")


def _holder(query: dict[str, list[str]]) -> str | None:
    values = query.get("holder")
    if not values:
        return None
    if not _HOLDER.fullmatch(values[0]):
        raise _Error(400, "holder must be 1 to 64 letters, digits, - or _")
    return values[0]


def _field_holder(body: dict) -> str:
    holder = body.get("holder")
    if not isinstance(holder, str) or not _HOLDER.fullmatch(holder):
        raise _Error(400, "holder must be 1 to 64 letters, digits, - or _")
    return holder


def _view(query: dict[str, list[str]], views: tuple[str, ...]) -> str:
    view = (query.get("view") or [views[0]])[0]
    if view not in views:
        raise _Error(400, f"view must be {' or '.join(views)}, got {view[:20]!r}")
    return view


def _int_param(query: dict[str, list[str]], name: str, default: int, low: int, high: int) -> int:
    values = query.get(name)
    if not values:
        return default
    text = values[0]
    if not (text.isascii() and text.isdigit()) or not low <= int(text) <= high:
        raise _Error(400, f"{name} must be an integer in {low}..{high}, got {text[:20]!r}")
    return int(text)
