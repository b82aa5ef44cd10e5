"""A sweep on a real multi-process Ray cluster (`ray start --head` plus workers on this machine):
it runs when every node sees the sweep directory, and refuses to start, naming the node, when a
worker sees another filesystem there (its own mount namespace, a tmpfs over the directory)."""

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


def _start(*args: str, temp: str, namespace_over: Path | None = None) -> None:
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
        done = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=120)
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
    cmd = [sys.executable, "-m", "dadagger.cli", "sweep", str(file), "--out", str(out)]
    cmd += ["--backend", "ray", "--ray-address", address, "--quiet"]
    return subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=300)


def test_a_sweep_needs_every_node_to_see_its_directory(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short socket paths
    (port,) = _free_ports(1)
    address = f"127.0.0.1:{port}"
    try:
        _start("--head", f"--port={port}", "--num-cpus=0", temp=temp)
        _start(f"--address={address}", "--num-cpus=1", temp=temp)
        seen = _sweep(tmp_path, shared / "ok", address)
        assert seen.returncode == 0, seen.stderr
        assert (shared / "ok" / "runs" / "dagger-s0" / "state.json").exists()

        _start(f"--address={address}", "--num-cpus=1", temp=temp, namespace_over=shared)
        blind = _sweep(tmp_path, shared / "blind", address)
        assert blind.returncode != 0
        assert "--backend ray: the sweep directory" in blind.stderr, blind.stderr
        assert "every node sees" in blind.stderr and "FileNotFoundError" in blind.stderr
        assert "Traceback" not in blind.stderr
        assert not (shared / "blind" / "runs").exists()  # nothing started
        assert not list((shared / "blind").glob(".ray-probe-*"))  # the probe file removed
    finally:
        _stop(temp)
        shutil.rmtree(temp, ignore_errors=True)
