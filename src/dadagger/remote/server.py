"""``dadagger serve RUN_DIR``: the labelling page and the JSON API over a run's label queue.

Stdlib only (ThreadingHTTPServer). Every request needs the token; routes are fixed, so nothing
outside the run directory is read or written; a bad request gets a 4xx and the server goes on.
"""

from __future__ import annotations

import hmac
import json
import os
import secrets
import sys
import threading
import traceback
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, unquote, urlsplit

from dadagger.atomic import atomic_write_bytes
from dadagger.errors import UserError
from dadagger.remote.queue import LabelQueue, Refused

SERVE_FILE = "serve.json"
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


class LabelServer(ThreadingHTTPServer):
    """The HTTP server of one run directory's queue."""

    daemon_threads = True

    def __init__(self, run_dir: str | Path, host: str, port: int, token: str) -> None:
        self.run_dir, self.token = Path(run_dir), token
        self.queue = LabelQueue(self.run_dir)
        self.lock = threading.Lock()  # one SQLite connection, one request at a time on it
        self.page = resources.files("dadagger.remote").joinpath("page.html").read_bytes()
        super().__init__((host, port), _Handler)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        if isinstance(host, bytes | bytearray):  # typeshed allows it; an AF_INET server has str
            host = host.decode()
        return f"http://{host}:{port}/?token={self.token}"

    def server_close(self) -> None:
        super().server_close()
        self.queue.close()


def open_server(
    run_dir: str | Path, host: str = "127.0.0.1", port: int = 8765, *, new_token: bool = False
) -> LabelServer:
    """Bind the server and write ``RUN_DIR/serve.json`` (mode 0600) with its URL and token; the
    token of an earlier serve.json is kept (labellers go on after a restart) unless
    ``new_token``."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    token = None if new_token else _saved_token(run_dir)
    try:
        server = LabelServer(run_dir, host, port, token or secrets.token_urlsafe(32))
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
    run_dir: str | Path, host: str = "127.0.0.1", port: int = 8765, *, new_token: bool = False
) -> None:
    """Serve until interrupted."""
    server = open_server(run_dir, host, port, new_token=new_token)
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

    def do_GET(self) -> None:
        self._handle("GET")

    def do_POST(self) -> None:
        self._handle("POST")

    def do_DELETE(self) -> None:
        self._handle("DELETE")

    def do_PUT(self) -> None:
        self._handle("PUT")

    def log_message(self, format: str, *args: object) -> None:
        pass  # requests carry the token in their address: no access log

    def _handle(self, method: str) -> None:
        try:
            url = urlsplit(self.path)
            try:
                query = parse_qs(url.query, max_num_fields=10)
            except ValueError:
                raise _Error(400, "too many query parameters") from None
            if not self._authorised(query):
                raise _Error(
                    401,
                    "missing or wrong token: send 'Authorization: Bearer TOKEN' (see serve.json)",
                )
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

    def _authorised(self, query: dict[str, list[str]]) -> bool:
        header = self.headers.get("Authorization", "")
        given = header[7:] if header[:7].lower() == "bearer " else (query.get("token") or [""])[0]
        return hmac.compare_digest(given.encode("utf-8", "replace"), self.server.token.encode())

    def _route(self, method: str, path: str, query: dict[str, list[str]]) -> None:
        routes = {
            "/": ("GET",),
            "/index.html": ("GET",),
            "/api/v1/queries": ("GET",),
            "/api/v1/labels": ("POST",),
            "/api/v1/status": ("GET",),
        }
        if path.startswith("/api/v1/labels/"):
            if method != "DELETE":
                raise _Error(405, f"{method} {path}: only DELETE (undo a label)")
            with self.server.lock:
                self.server.queue.retract(unquote(path[len("/api/v1/labels/") :]))
            return self._json(200, {"retracted": 1})
        if path not in routes:
            raise _Error(404, f"no route {path}")
        if method not in routes[path]:
            raise _Error(405, f"{method} {path}: use {' or '.join(routes[path])}")
        if path in ("/", "/index.html"):
            return self._send(200, self.server.page, "text/html; charset=utf-8", _PAGE_HEADERS)
        if path == "/api/v1/status":
            with self.server.lock:
                return self._json(200, self.server.queue.status())
        if path == "/api/v1/queries":
            limit = _int_param(query, "limit", 10, 1, MAX_LIMIT)
            context = _int_param(query, "context", 0, 0, 1)
            with self.server.lock:
                items, remaining = self.server.queue.lease(limit, context=bool(context))
            body = '{"queries": [' + ", ".join(items) + f'], "remaining": {remaining}}}'
            return self._send(200, body.encode(), "application/json")
        labels = self._labels()
        with self.server.lock:
            accepted = self.server.queue.answer(labels)
        self._json(200, {"accepted": accepted})

    def _labels(self) -> list:
        length = self.headers.get("Content-Length")
        if length is None or not length.isdigit():
            raise _Error(411, "a Content-Length header is required")
        if int(length) > MAX_BODY:
            self.close_connection = True
            raise _Error(413, f"request body over {MAX_BODY} bytes")
        raw = self.rfile.read(int(length))
        try:
            body = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise _Error(
                400, f"body is not JSON (or nested too deeply): {str(exc)[:200]}"
            ) from None
        if not isinstance(body, dict) or not isinstance(body.get("labels"), list):
            raise _Error(
                400, 'expected a JSON object {"labels": [{"id": "...", "action": ...}, ...]}'
            )
        if set(body) - {"labels"}:
            raise _Error(
                400, f"unknown field(s) {', '.join(sorted(map(str, set(body) - {'labels'})))}"
            )
        if not 0 < len(body["labels"]) <= MAX_LABELS:
            raise _Error(
                400, f"between 1 and {MAX_LABELS} labels per request, got {len(body['labels'])}"
            )
        return body["labels"]

    def _json(self, status: int, obj: object) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json")

    def _send(
        self, status: int, body: bytes, content_type: str, headers: dict[str, str] | None = None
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
            self.wfile.write(body)
        except (ConnectionError, TimeoutError):
            self.close_connection = True


def _int_param(query: dict[str, list[str]], name: str, default: int, low: int, high: int) -> int:
    values = query.get(name)
    if not values:
        return default
    text = values[0]
    if not (text.isascii() and text.isdigit()) or not low <= int(text) <= high:
        raise _Error(400, f"{name} must be an integer in {low}..{high}, got {text[:20]!r}")
    return int(text)
