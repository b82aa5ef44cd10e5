"""Who reaches ``dadagger serve`` and how: the labellers' tokens (``RUN_DIR/labellers.json``),
one serve per run directory (a lock held while it serves), the addresses another machine can
open, and the private files (mode 0600) that hold the tokens."""

from __future__ import annotations

import json
import os
import re
import secrets
import socket
import tempfile
from pathlib import Path

from dadagger.errors import UserError
from dadagger.interfaces.remote.queue import QUEUE_FILE, LabelQueue
from dadagger.storage.atomic import fsync

try:
    import fcntl
except ImportError:  # not POSIX: no lock, a second serve of a run is not refused
    fcntl = None  # type: ignore[assignment]

SERVE_FILE = "serve.json"
LOCK_FILE = "serve.lock"  # locked (flock) while a serve of the run directory is live
LABELLERS_FILE = "labellers.json"  # {name: token}, mode 0600; a name removed is revoked at once
NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")  # a labeller's name, a lease holder's id
WILDCARDS = ("0.0.0.0", "::", "")


def write_private(path: Path, text: str) -> None:
    """``path`` holds ``text`` (mode 0600), durably, replaced at once: written under a
    temporary name of its own (two serves starting at the same moment must not share one),
    fsynced, renamed over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:  # mkstemp: mode 0600 from its creation on
            f.write(text)
        fsync(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync(path.parent)


def claim(run_dir: Path) -> int | None:
    """Lock ``run_dir`` for one serve (released when its process ends, or by :func:`unclaim`);
    a live serve of it already: a one-line refusal naming it."""
    if fcntl is None:
        return None
    fd = os.open(run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        try:
            info = json.loads((run_dir / SERVE_FILE).read_text())
            where = f" (pid {int(info['pid'])}, port {int(info['port'])})"
        except (OSError, ValueError, KeyError, TypeError):
            where = ""
        raise UserError(
            f"dadagger serve: {run_dir} is served already{where}: open that serve's address "
            f"(in {run_dir / SERVE_FILE}), or stop it first"
        ) from None
    return fd


def unclaim(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)  # closing the descriptor releases its flock


def reachable_hosts(host: str) -> list[str]:
    """What another machine opens to reach a server bound to ``host``: for a wildcard
    (``0.0.0.0``, ``::``), this machine's addresses (the one it reaches the network by first,
    then those its name resolves to, loopback last and only if there is nothing else) and its
    name when it resolves; else ``host`` itself."""
    if host not in WILDCARDS:
        return [host]
    family = socket.AF_INET6 if host == "::" else socket.AF_INET
    found: list[str] = []
    probe = socket.socket(family, socket.SOCK_DGRAM)
    try:  # a UDP "connect" sends nothing: it only picks the interface a route goes out by
        probe.connect(("2001:db8::1" if family == socket.AF_INET6 else "192.0.2.1", 9))
        found.append(probe.getsockname()[0])
    except OSError:
        pass
    finally:
        probe.close()
    name = socket.gethostname()
    try:
        named = [str(info[4][0]) for info in socket.getaddrinfo(name, None, family)]
    except OSError:
        named = []
    found += [a for a in named if a not in found]
    loopback = [a for a in found if a.startswith("127.") or a == "::1"]
    hosts = [a for a in found if a not in loopback] or loopback or ["127.0.0.1"]
    hosts = [f"[{a}]" if ":" in a else a for a in hosts]
    return hosts + ([name] if named and name not in hosts else [])


def read_labellers(run_dir: str | Path) -> dict[str, str]:
    """``RUN_DIR/labellers.json``: {name: token}; empty when there is none."""
    try:
        found = json.loads((Path(run_dir) / LABELLERS_FILE).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(found, dict):
        return {}
    return {k: v for k, v in found.items() if isinstance(v, str) and len(v) >= 32}


def check_names(names: list[str]) -> None:
    for name in names:
        if not NAME.fullmatch(name):
            raise UserError(f"--labeller {name!r}: letters, digits, - and _ only (1 to 64)")


def add_labellers(run_dir: str | Path, names: list[str]) -> dict[str, str]:
    """Give each new name of ``names`` a token (names known keep theirs); all tokens."""
    check_names(names)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    tokens = read_labellers(run_dir)
    new = {name: secrets.token_urlsafe(32) for name in names if name not in tokens}
    if new:
        tokens |= new
        write_private(run_dir / LABELLERS_FILE, json.dumps(tokens, indent=2) + "\n")
    return tokens


def revoke_labellers(run_dir: str | Path, names: list[str]) -> list[str]:
    """Remove ``names``' tokens (a running server refuses them from its next request); the
    names that were not there."""
    tokens = read_labellers(run_dir)
    unknown = [name for name in names if name not in tokens]
    for name in names:
        tokens.pop(name, None)
    write_private(Path(run_dir) / LABELLERS_FILE, json.dumps(tokens, indent=2) + "\n")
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
