"""A sweep on a real multi-process Ray cluster (`ray start --head` plus workers on this machine):
it runs when every node sees the sweep directory, and refuses to start, naming the node, when a
worker sees another filesystem there (its own mount namespace, a tmpfs over the directory)."""

import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import yaml

pytest.importorskip("ray")
pytestmark = pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() != 0 or not shutil.which("unshare"),
    reason="a worker with its own view of the filesystem needs root and unshare(1)",
)
RAY = str(Path(sys.executable).with_name("ray"))
ENV = os.environ | {"RAY_USAGE_STATS_ENABLED": "0"}
SWEEP = {
    "base": {"iterations": 1, "eval_episodes": 1, "num_envs": 1, "epochs": 2, "hidden": [8]},
    "grid": [{"method": ["dagger"]}],
    "seeds": [0],
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(*args: str, namespace_over: Path | None = None) -> None:
    cmd = [RAY, "start", *args, "--disable-usage-stats"]
    if namespace_over is not None:  # a worker whose view of `namespace_over` is an empty tmpfs
        mount = f"mount -t tmpfs tmpfs {namespace_over} && exec " + " ".join(cmd)
        cmd = ["unshare", "--mount", "--propagation", "private", "sh", "-c", mount]
    subprocess.run(cmd, env=ENV, check=True, capture_output=True, timeout=120)


def _sweep(tmp_path: Path, out: Path, address: str) -> subprocess.CompletedProcess:
    file = tmp_path / "tiny.yaml"
    file.write_text(yaml.safe_dump(SWEEP))
    cmd = [sys.executable, "-m", "dadagger.cli", "sweep", str(file), "--out", str(out)]
    cmd += ["--backend", "ray", "--ray-address", address, "--quiet"]
    return subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=300)


def test_a_sweep_needs_every_node_to_see_its_directory(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    port, temp = _free_port(), tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short socket paths
    address = f"127.0.0.1:{port}"
    try:
        _start("--head", f"--port={port}", "--num-cpus=0", f"--temp-dir={temp}")
        _start(f"--address={address}", "--num-cpus=1")
        seen = _sweep(tmp_path, shared / "ok", address)
        assert seen.returncode == 0, seen.stderr
        assert (shared / "ok" / "runs" / "dagger-s0" / "state.json").exists()

        _start(f"--address={address}", "--num-cpus=1", namespace_over=shared)
        blind = _sweep(tmp_path, shared / "blind", address)
        assert blind.returncode != 0
        assert "--backend ray: the sweep directory" in blind.stderr, blind.stderr
        assert "every node sees" in blind.stderr and "FileNotFoundError" in blind.stderr
        assert "Traceback" not in blind.stderr
        assert not (shared / "blind" / "runs").exists()  # nothing started
        assert not list((shared / "blind").glob(".ray-probe-*"))  # the probe file removed
    finally:
        subprocess.run([RAY, "stop", "--force"], env=ENV, capture_output=True, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)
