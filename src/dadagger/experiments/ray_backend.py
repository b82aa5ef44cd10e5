"""Sweeps as Ray tasks, on a cluster whose nodes share the sweep directory or do not.

Where every node sees the sweep directory at the same path (NFS, or one machine), each task runs
its run there in place. Where some node does not (most KubeRay and autoscaled clusters), each
task runs its run in a scratch directory on its node and ships every commit back: the files the
commit changed, through Ray's object store, to this process, which writes them into the sweep
directory in commit order (state.json last). The sweep directory so holds every run's last
commit, as a shared filesystem would: ``dadagger report`` and resume read it unchanged, and a
run whose worker or node is lost is run again, elsewhere, from that commit.
"""

from __future__ import annotations

import io
import os
import secrets
import shutil
import tarfile
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

from dadagger.errors import UserError
from dadagger.experiments.task import run_one
from dadagger.storage.atomic import atomic_write_bytes
from dadagger.storage.rundir import RunDir

STATE, LOCK = "state.json", ".lock"


def _files(run: Path) -> dict[str, tuple[int, int, int]]:
    """Every file of a run directory but its lock, by relative path: (size, mtime, inode)."""
    out = {}
    for path in run.rglob("*"):
        if path.is_file() and path.name != LOCK:
            st = path.stat()
            out[path.relative_to(run).as_posix()] = (st.st_size, st.st_mtime_ns, st.st_ino)
    return out


def pack(run: Path) -> bytes | None:
    """A committed run directory as an (uncompressed) tar; None where nothing is committed."""
    if not (run / STATE).exists():
        return None
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for rel in sorted(_files(run)):
            tar.add(run / rel, arcname=rel, recursive=False)
    return buf.getvalue()


def unpack(blob: bytes, run: Path) -> None:
    run.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(blob), mode="r") as tar:
        tar.extractall(run, filter="data")


class Shipper:
    """``on_commit`` of a run in a scratch directory: puts ``(name, changed, manifest)`` on a
    queue after each commit (the bytes of every file added or changed since the last one, and
    the names of all files now there) and waits until the queue holds it."""

    def __init__(self, run: Path, name: str, queue: Any) -> None:
        self.run, self.name, self.queue = run, name, queue
        self.seen = _files(run)

    def __call__(self) -> None:
        now = _files(self.run)
        changed = {
            rel: (self.run / rel).read_bytes() for rel in now if self.seen.get(rel) != now[rel]
        }
        self.queue.put((self.name, changed, sorted(now)))
        self.seen = now


def apply_commit(run: Path, changed: dict[str, bytes], manifest: list[str]) -> None:
    """Write a shipped commit into ``run`` in the order the run wrote it: every changed file but
    state.json, then state.json, then remove the files the run no longer has (none of which the
    new state.json names), so that ``run`` holds one commit or the next, never a mixture."""
    for rel in sorted(changed):
        if rel != STATE:
            path = _inside(run, rel)
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(path, changed[rel])
    if STATE in changed:
        atomic_write_bytes(run / STATE, changed[STATE])
    keep = set(manifest)
    for rel in _files(run):
        if rel not in keep:
            (run / rel).unlink()


def _inside(run: Path, rel: str) -> Path:
    path = (run / rel).resolve()
    if not path.is_relative_to(run.resolve()):
        raise ValueError(f"a shipped file outside its run directory: {rel!r}")
    return path


def run_shipped(cfg_dict: dict, name: str, snapshot: bytes | None, queue: Any) -> dict:
    """A Ray task: ``run_one`` in a scratch directory seeded with the run's last commit
    (``snapshot``), shipping each commit on ``queue``."""
    scratch = Path(tempfile.mkdtemp(prefix="dadagger-run-"))
    try:
        run = scratch / name
        if snapshot is not None:
            unpack(snapshot, run)
        return run_one(cfg_dict, str(run), on_commit=Shipper(run, name, queue))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _sees(probe: str, token: str) -> str:
    """Empty if this process reads ``probe`` holding ``token`` and may write beside it; else why."""
    path = Path(probe)
    try:
        if path.read_text() != token:
            return f"{path} holds something else there"
        check = path.with_name(path.name + f".{os.getpid()}")
        check.write_text(token)
        check.unlink()
    except OSError as exc:
        return f"{type(exc).__name__}: {exc.strerror or exc}"
    return ""


class RayBackend:
    """The sweep's engine on Ray (see the module docstring); ``ship`` once ``prepare`` found a
    node that does not see the sweep directory."""

    retries = 2  # a run whose worker or node is lost is resubmitted this often

    def __init__(self, workers: int | None, ray_address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise UserError("--backend ray needs Ray: pip install 'dadagger[ray]'") from None
        self.ray, self._owns = ray, not ray.is_initialized()
        if self._owns:
            if ray_address:
                ray.init(address=ray_address)
            else:
                ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False)
        self.slots = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        # Ray's own retries would rerun a task from its first arguments; a lost run is
        # resubmitted by the sweep instead, from its last commit
        self._task = ray.remote(num_cpus=1, max_retries=0)(run_one)
        self._shipped = ray.remote(num_cpus=1, max_retries=0)(run_shipped)
        self.ship, self.queue = False, cast(Any, None)
        self._held: dict[Any, RunDir] = {}  # a shipped run's directory here, locked meanwhile
        self._runs: dict[str, Path] = {}

    def prepare(self, out: Path, say: Callable[[str], None]) -> None:
        """Ship commits if some node with CPUs does not read and write ``out`` as this process
        does: a probe file with a fresh token is read back by one task pinned to each node."""
        from ray.util.queue import Queue
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        probe = out.resolve() / f".ray-probe-{secrets.token_hex(8)}"
        token = secrets.token_hex(16)
        atomic_write_bytes(probe, token.encode())
        nodes = [
            n for n in self.ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU")
        ]
        task = self.ray.remote(num_cpus=0, max_retries=0)(_sees)
        try:
            answers = self.ray.get(
                [
                    task.options(
                        scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
                    ).remote(str(probe), token)
                    for n in nodes
                ]
            )
        finally:
            probe.unlink(missing_ok=True)
        blind = [
            f"node {n['NodeManagerAddress']} ({n['NodeID'][:8]}): {why}"
            for n, why in zip(nodes, answers, strict=True)
            if why
        ]
        if blind:
            self.ship, self.queue = True, Queue(actor_options={"num_cpus": 0})
            say(
                f"--backend ray: not every node sees {out} ({'; '.join(blind)}): each run runs "
                "in a scratch directory on its node and ships every commit here"
            )

    def submit(self, cfg_dict: dict, path: str):
        if not self.ship:
            return self._task.remote(cfg_dict, path)
        run = Path(path)
        held = RunDir(run)  # as a run in place would: one process per run directory
        try:
            snapshot = pack(run)
        except BaseException:
            held.close()
            raise
        self._runs[run.name] = run
        handle = self._shipped.remote(cfg_dict, run.name, snapshot, self.queue)
        self._held[handle] = held
        return handle

    def _drain(self) -> None:
        assert self.queue is not None
        while not self.queue.empty():
            for name, changed, manifest in self.queue.get_nowait_batch(self.queue.qsize()):
                apply_commit(self._runs[name], changed, manifest)

    def wait(self, handles: list) -> list:
        if not self.ship:
            return self.ray.wait(handles, num_returns=1)[0]
        while True:  # commits are written here while the runs go on
            ready = self.ray.wait(handles, num_returns=1, timeout=1.0)[0]
            self._drain()
            if ready:
                return ready

    def result(self, handle) -> dict:
        try:
            return self.ray.get(handle)
        except self.ray.exceptions.RayTaskError as exc:  # run_one never raises: a bug around it
            return {"ok": False, "error": f"Ray: {type(exc).__name__}: {exc}"}
        except Exception as exc:  # the task's worker or node died
            return {"ok": False, "lost": True, "error": f"Ray: {type(exc).__name__}: {exc}"}
        finally:
            if handle in self._held:
                self._drain()  # a task puts its commits before it returns
                held = self._held.pop(handle)
                held.close(remove_created=not (held.path / STATE).exists())  # nothing shipped

    def close(self) -> None:
        for held in self._held.values():
            held.close()
        if self._owns:
            self.ray.shutdown()
