"""A sweep on a real multi-process Ray cluster (`ray start --head` plus workers on this machine):
in place when every node sees the sweep directory, and shipping its commits when a worker sees
another filesystem there (its own mount namespace, a tmpfs over the directory)."""

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("ray")  # an optional extra (".[ray]"), not part of the package itself


def _can_unshare_mounts() -> str | None:
    """Why this machine cannot give a process its own mount namespace, or None where it can:
    the capability itself is probed (root alone is not enough in an unprivileged container)."""
    if not shutil.which("unshare"):
        return "unshare(1) is not installed"
    probe = ["unshare", "--mount", "--propagation", "private", "sh", "-c", "mount -t tmpfs t /mnt"]
    done = subprocess.run(probe, capture_output=True, text=True, timeout=30)
    if done.returncode != 0:
        return f"no mount namespace here: {done.stderr.strip() or done.returncode}"
    return None


_WHY = _can_unshare_mounts()
pytestmark = pytest.mark.skipif(
    _WHY is not None, reason=f"a worker with its own view of the filesystem: {_WHY}"
)
RAY = str(Path(sys.executable).with_name("ray"))
ENV = os.environ | {"RAY_USAGE_STATS_ENABLED": "0"}
SWEEP = {
    "base": {"iterations": 1, "eval_episodes": 1, "num_envs": 1, "epochs": 2, "hidden": [8]},
    "grid": [{"method": ["dagger"]}],
    "seeds": [0],
}
# the fixed ports `ray start` would otherwise take at their defaults (10001, 8265's agents, ...),
# so a cluster of this test never meets another Ray instance on the machine (worker ports are
# picked from a range, skipping taken ones)
PORT_FLAGS = (
    "--node-manager-port",
    "--object-manager-port",
    "--ray-client-server-port",
    "--dashboard-agent-listen-port",
    "--dashboard-agent-grpc-port",
    "--runtime-env-agent-port",
    "--metrics-export-port",
)


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _start(
    *args: str, temp: str, namespace_over: Path | None = None, env: dict | None = None
) -> None:
    """`ray start` with this test's own ports and temp dir; a port taken between the probe and
    the start (another process on the machine) gets one retry with fresh ports."""
    for attempt in range(2):
        ports = _free_ports(len(PORT_FLAGS))
        cmd = [RAY, "start", *args, "--disable-usage-stats"]
        cmd += [f"{flag}={port}" for flag, port in zip(PORT_FLAGS, ports, strict=True)]
        if "--head" in args:  # head-only options; the workers take the head's temp dir
            cmd += [f"--temp-dir={temp}", "--include-dashboard=false"]
        if namespace_over is not None:  # a worker whose view of `namespace_over` is an empty tmpfs
            mount = f"mount -t tmpfs tmpfs {namespace_over} && exec " + " ".join(cmd)
            cmd = ["unshare", "--mount", "--propagation", "private", "sh", "-c", mount]
        done = subprocess.run(
            cmd, env=ENV | (env or {}), capture_output=True, text=True, timeout=120
        )
        if done.returncode == 0:
            return
        if attempt == 1:
            raise AssertionError(f"ray start failed twice: {done.stdout}\n{done.stderr}")


def _stop(temp: str) -> None:
    """Stop only this test's cluster: every process whose command line names its temp dir
    (`ray stop` would stop every Ray instance of the machine, another user's included)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        mine = []
        for proc in Path("/proc").iterdir():
            try:
                if proc.name.isdigit() and temp in (proc / "cmdline").read_bytes().decode(
                    errors="replace"
                ):
                    mine.append(int(proc.name))
            except OSError:
                continue
        for pid in mine:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
        if not mine:
            return
        time.sleep(2)


def _sweep(tmp_path: Path, out: Path, address: str) -> subprocess.CompletedProcess:
    file = tmp_path / "tiny.yaml"
    file.write_text(yaml.safe_dump(SWEEP))
    cmd = [sys.executable, "-m", "dadagger.interfaces.cli", "sweep", str(file), "--out", str(out)]
    cmd += ["--backend", "ray", "--ray-address", address, "--quiet"]
    return subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=300)


@contextlib.contextmanager
def _cluster(*workers: dict):
    """A head without CPUs and one 1-CPU worker per ``workers`` entry (``_start``'s keywords);
    yields the address."""
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short socket paths
    (port,) = _free_ports(1)
    address = f"127.0.0.1:{port}"
    try:
        _start("--head", f"--port={port}", "--num-cpus=0", temp=temp)
        for worker in workers:
            _start(f"--address={address}", "--num-cpus=1", temp=temp, **worker)
        yield address
    finally:
        _stop(temp)
        shutil.rmtree(temp, ignore_errors=True)


def _state(out: Path) -> dict:
    import json

    return json.loads((out / "runs" / "dagger-s0" / "state.json").read_text())


def test_a_sweep_runs_whether_or_not_its_nodes_share_its_directory(tmp_path):
    """On shared storage each run runs in place. On a worker that sees another filesystem
    there, each run runs in a scratch directory and ships its commits to the sweep directory:
    a worker killed at its second commit is resumed from the first, and the run ends with the
    same dataset as the run in place; report reads it as any other."""
    shared = tmp_path / "shared"
    shared.mkdir()
    with _cluster({}) as address:
        seen = _sweep(tmp_path, shared / "ok", address)
    assert seen.returncode == 0, seen.stderr
    assert "ships every commit" not in seen.stderr
    in_place = _state(shared / "ok")
    assert in_place["completed"] == 1

    blind_worker = {"namespace_over": shared, "env": {"DADAGGER_CRASH_AT": "commit:2"}}
    with _cluster(blind_worker) as address:
        shipped = _sweep(tmp_path, shared / "blind", address)
    assert shipped.returncode == 0, shipped.stderr
    assert "not every node sees" in shipped.stderr and "FileNotFoundError" in shipped.stderr
    assert "ships every commit here" in shipped.stderr
    assert "resumes after iteration 0, elsewhere" in shipped.stderr, shipped.stderr  # killed once
    assert "Traceback" not in shipped.stderr
    state = _state(shared / "blind")
    assert state["completed"] == 1
    assert state["dataset_sha256"] == in_place["dataset_sha256"]
    assert state["metrics"][-1]["eval_return_mean"] == in_place["metrics"][-1]["eval_return_mean"]
    assert not list((shared / "blind").glob(".ray-probe-*"))  # the probe file removed
    report = subprocess.run(
        [sys.executable, "-m", "dadagger.interfaces.cli", "report", str(shared / "blind")],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert report.returncode == 0, report.stderr
