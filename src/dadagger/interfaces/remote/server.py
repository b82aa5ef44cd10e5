"""``dadagger serve RUN_DIR``: the labelling page and the JSON API over a run's label queue.

The standard library's ThreadingHTTPServer (the queue brings numpy and Pillow). Every request
needs the token; routes are fixed, so nothing outside the run directory is read or written; a
bad request gets a 4xx and the server goes on.
"""

from __future__ import annotations

import hmac
import json
import os
import secrets
import ssl
import sys
import threading
import traceback
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, unquote, urlsplit

from dadagger.errors import UserError
from dadagger.interfaces.remote.access import (
    SERVE_FILE,
    WILDCARDS,
    add_labellers,
    check_names,
    claim,
    labeller_report,
    reachable_hosts,
    read_labellers,
    revoke_labellers,
    unclaim,
    write_private,
)
from dadagger.interfaces.remote.params import (
    MAX_LIMIT,
    BadRequest,
    holder_field,
    holder_param,
    int_param,
    labels_field,
    only,
    view_param,
)
from dadagger.interfaces.remote.queue import LabelQueue, Refused
from dadagger.storage.runstate import RunState

__all__ = [
    "LabelServer",
    "add_labellers",
    "labeller_report",
    "open_server",
    "read_labellers",
    "revoke_labellers",
    "serve",
    "task",
]

TASK_FILE = "labelling.json"  # the user's words for the page, over the env's (see task())
MAX_BODY = 1 << 20  # bytes of a request body
_PAGE_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
        "img-src data:; connect-src 'self'; base-uri 'none'; form-action 'none'; "
        "frame-ancestors 'none'"
    ),
    "Referrer-Policy": "no-referrer",  # the page's address holds the token
}
# what a browser opening the page with a wrong (or revoked) token reads, instead of JSON
_REFUSED_PAGE = b"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>dadagger: access refused</title></head>
<body style="font-family: system-ui, sans-serif; margin: 2rem; max-width: 40rem">
<h1>Access refused</h1>
<p>This address's token is not accepted: your access was revoked (or the token is wrong):
ask the run's owner for a new address.</p>
</body></html>
"""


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
        lock: int | None = None,
    ) -> None:
        self.run_dir, self.token, self.tls, self.lock_fd = Path(run_dir), token, tls, lock
        self.queue = LabelQueue(self.run_dir)
        self.lock = threading.Lock()  # one SQLite connection, one request at a time on it
        self.page = resources.files("dadagger.interfaces.remote").joinpath("page.html").read_bytes()
        super().__init__((host, port), _Handler)
        if tls is not None:
            self.socket = tls.wrap_socket(self.socket, server_side=True)

    def urls_for(self, token: str) -> list[str]:
        """The page's addresses with ``token``: one per host another machine may open (for a
        server on every interface, this machine's addresses and name; never 0.0.0.0)."""
        host, port = self.server_address[:2]
        if isinstance(host, bytes | bytearray):  # typeshed allows it; an AF_INET server has str
            host = host.decode()
        scheme = "https" if self.tls else "http"
        return [f"{scheme}://{h}:{port}/?token={token}" for h in reachable_hosts(host)]

    def url_for(self, token: str) -> str:
        return self.urls_for(token)[0]

    @property
    def urls(self) -> list[str]:
        return self.urls_for(self.token)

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
        unclaim(self.lock_fd)
        self.lock_fd = None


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
    serves HTTPS. One serve per run directory: a second one, while the first lives, is
    refused in one line."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    tls = None
    if certfile is not None:
        tls = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        try:
            tls.load_cert_chain(certfile, keyfile)
        except (OSError, ssl.SSLError) as exc:
            raise UserError(f"dadagger serve: cannot load --certfile/--keyfile ({exc})") from None
    elif keyfile is not None:
        raise UserError("dadagger serve: --keyfile needs --certfile")
    lock = claim(run_dir)
    token = None if new_token else _saved_token(run_dir)
    try:
        server = LabelServer(run_dir, host, port, token or secrets.token_urlsafe(32), tls, lock)
    except OSError as exc:
        unclaim(lock)
        raise UserError(
            f"dadagger serve: cannot listen on {host}:{port} ({exc.strerror or exc})"
        ) from None
    except BaseException:
        unclaim(lock)
        raise
    info = {
        "url": server.url,
        "urls": server.urls,
        "host": server.server_address[0],
        "port": server.server_address[1],
        "token": server.token,
        "pid": os.getpid(),
    }
    write_private(run_dir / SERVE_FILE, json.dumps(info, indent=2) + "\n")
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
    check_names(labellers)
    server = open_server(
        run_dir, host, port, new_token=new_token, certfile=certfile, keyfile=keyfile
    )
    try:
        tokens = add_labellers(run_dir, labellers)
    except BaseException:
        server.server_close()
        raise
    if host not in ("127.0.0.1", "localhost", "::1") and server.tls is None:
        print(
            "warning: serving on the network without TLS: the token travels in clear text "
            "(--certfile/--keyfile)",
            file=sys.stderr,
        )
    for name in labellers:
        print(f"labeller {name}: {server.url_for(tokens[name])}")
    print(f"labelling page: {server.url}")
    hosts = reachable_hosts(host)
    if host in WILDCARDS and len(hosts) > 1:
        print(f"(this machine is also {', '.join(hosts[1:])}: the same address with that host)")
    print(f"token and URL in {Path(run_dir) / SERVE_FILE}; Ctrl-C stops", flush=True)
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


def run_progress(run_dir: Path) -> tuple[int | None, bool]:
    """(the config's number of iterations, or None; whether state.json records the last)."""
    try:
        iterations = json.loads((run_dir / "config.json").read_text())["iterations"]
    except (OSError, ValueError, KeyError, TypeError):
        return None, False
    if not isinstance(iterations, int):
        return None, False
    completed = RunState.completed_in(run_dir)
    return iterations, completed >= 0 and completed >= iterations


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
                raise BadRequest(400, "too many query parameters") from None
            self._authorise(query)
            self._route(method, url.path, query)
        except BadRequest as exc:
            if exc.status == 401 and self._wants_page():
                self._send(401, _REFUSED_PAGE, "text/html; charset=utf-8", _PAGE_HEADERS)
            else:
                self._json(exc.status, {"error": exc.message})
        except Refused as exc:
            self._json(exc.status, {"error": exc.message, "problems": exc.problems})
        except (ConnectionError, TimeoutError):
            self.close_connection = True
        except Exception:
            traceback.print_exc(file=sys.stderr)
            self._json(500, {"error": "internal error (see the server's output)"})

    def _wants_page(self) -> bool:
        """A browser opening the page (a reload included): it reads HTML, not JSON."""
        path = urlsplit(self.path).path
        return path in ("/", "/index.html") and "text/html" in self.headers.get("Accept", "")

    def _authorise(self, query: dict[str, list[str]]) -> None:
        header = self.headers.get("Authorization", "")
        given = header[7:] if header[:7].lower() == "bearer " else (query.get("token") or [""])[0]
        labeller = self.server.labeller_of(given)
        if labeller is False:
            raise BadRequest(
                401, "missing or wrong token: send 'Authorization: Bearer TOKEN' (see serve.json)"
            )
        self.labeller = labeller if isinstance(labeller, str) else None

    def _route(self, method: str, path: str, query: dict[str, list[str]]) -> None:
        queue, lock = self.server.queue, self.server.lock
        for prefix, allowed in (("/api/v1/labels/", "DELETE"), ("/api/v1/queries/", "GET")):
            if path.startswith(prefix):
                if method != allowed:
                    raise BadRequest(405, f"{method} {path}: use {allowed}")
                qid = unquote(path[len(prefix) :])
                with lock:
                    if allowed == "GET":
                        context = bool(int_param(query, "context", 0, 0, 1))
                        clip = view_param(query, ("api", "clip")) == "clip"
                        one = queue.query(qid, context=context, clip=clip)
                        return self._send(200, one.encode())
                    queue.retract(qid, holder_param(query))
                return self._json(200, {"retracted": 1})
        routes = {
            "/": "GET",
            "/index.html": "GET",
            "/api/v1/queries": "GET",
            "/api/v1/labels": "GET or POST",
            "/api/v1/status": "GET",
            "/api/v1/task": "GET",
            "/api/v1/labellers": "GET",
            "/api/v1/heartbeat": "POST",
            "/api/v1/release": "POST",
        }
        if path not in routes:
            raise BadRequest(404, f"no route {path}")
        if method not in routes[path].split(" or "):
            raise BadRequest(405, f"{method} {path}: use {routes[path]}")
        if path in ("/", "/index.html"):
            return self._send(200, self.server.page, "text/html; charset=utf-8", _PAGE_HEADERS)
        if path == "/api/v1/status":
            with lock:
                return self._json(200, self._status(holder_param(query)))
        if path == "/api/v1/task":
            with lock:
                from_env = queue.meta("task")
            return self._json(200, task(self.server.run_dir, from_env))
        if path == "/api/v1/labellers":
            with lock:
                return self._json(200, {"labellers": queue.labellers()})
        if path == "/api/v1/labels" and method == "GET":
            holder = holder_param(query)
            if holder is None:
                raise BadRequest(400, "GET /api/v1/labels needs holder=HOLDER")
            with lock:
                return self._json(200, {"labels": queue.labels_of(holder)})
        if path == "/api/v1/queries":
            limit = int_param(query, "limit", 10, 1, MAX_LIMIT)
            with_context = int_param(query, "context", 0, 0, 1)
            view = view_param(query, ("api", "page"))
            with lock:
                items, remaining = queue.lease(
                    limit,
                    context=bool(with_context),
                    holder=holder_param(query),
                    page=view == "page",
                )
            listing = '{"queries": [' + ", ".join(items) + f'], "remaining": {remaining}}}'
            return self._send(200, listing.encode())
        body = self._body()
        if path == "/api/v1/labels":
            labels = labels_field(body)
            by = None if body.get("holder") is None else holder_field(body)
            with lock:
                accepted, already = queue.answer(labels, self.labeller, by)
            return self._json(200, {"accepted": accepted, "already": already})
        holder = holder_field(body)
        if path == "/api/v1/heartbeat":
            only(body, {"holder"})
            with lock:
                queue.heartbeat(holder)
                return self._json(200, self._status(holder))
        only(body, {"holder", "ids", "skipped", "after_seconds"})
        ids = body.get("ids")
        if ids is not None and not (
            isinstance(ids, list) and len(ids) <= MAX_LIMIT and all(isinstance(i, str) for i in ids)
        ):
            raise BadRequest(400, f"ids must be a list of at most {MAX_LIMIT} query ids")
        skipped = body.get("skipped", False)
        if not isinstance(skipped, bool):
            raise BadRequest(400, "skipped must be true or false")
        after = body.get("after_seconds", 0)
        if isinstance(after, bool) or not isinstance(after, int | float) or not 0 <= after <= 10:
            raise BadRequest(400, "after_seconds must be a number in [0, 10]")
        with lock:
            released = queue.release(holder, ids, skipped=skipped, after=float(after))
        self._json(200, {"released": released})

    def _status(self, holder: str | None) -> dict:
        status = self.server.queue.status(holder)
        status["iterations"], status["finished"] = run_progress(self.server.run_dir)
        status["labeller"] = self.labeller
        return status

    def _body(self) -> dict:
        length = self.headers.get("Content-Length")
        if length is None or not length.isdigit():
            raise BadRequest(411, "a Content-Length header is required")
        if int(length) > MAX_BODY:
            self.close_connection = True
            raise BadRequest(413, f"request body over {MAX_BODY} bytes")
        raw = self.rfile.read(int(length))
        try:
            body = json.loads(raw.decode("utf-8"))
        except ValueError as exc:
            if "integer string conversion" in str(exc):  # Python's guard on huge integers
                raise BadRequest(400, "body has an integer of over 4300 digits") from None
            raise BadRequest(400, f"body is not JSON: {str(exc)[:200]}") from None
        except RecursionError:
            raise BadRequest(400, "body is not JSON (or nested too deeply)") from None
        if not isinstance(body, dict):
            raise BadRequest(400, "expected a JSON object")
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
