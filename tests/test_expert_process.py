"""The expert's child process: the same labels as in this process, errors that name the expert,
and a hung or crashing expert stopped for real (its process and what it started are gone)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from dadagger.errors import UserError
from dadagger.experts import CheckedExpert, load_expert, open_expert
from dadagger.experts.process import ExpertProcess

EXPERTS = textwrap.dedent("""
    import os, signal, subprocess, time
    import numpy as np

    def hangs(obs):
        child = subprocess.Popen(["sleep", "600"])  # what a stuck expert started must die too
        with open(os.environ["PIDS"], "w") as f:
            f.write(f"{os.getpid()} {child.pid}")
        time.sleep(600)

    def segfaults(obs):
        os.kill(os.getpid(), signal.SIGSEGV)

    calls = 0

    def flaky(obs):
        global calls
        calls += 1
        if calls == 1:
            raise RuntimeError("first call fails")
        return -obs
""")


def alive(pid: int) -> bool:
    """Running (a zombie, dead but not yet reaped by its parent, is not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.fixture
def experts(tmp_path, monkeypatch):
    path = tmp_path / "experts.py"
    path.write_text(EXPERTS)
    monkeypatch.setenv("PIDS", str(tmp_path / "pids"))
    return path


def test_labels_equal_the_expert_in_this_process():
    obs = np.random.default_rng(0).normal(size=(7, 2)).astype(np.float32)
    with ExpertProcess("point-mass", timeout=60) as expert:
        assert expert.uses_privileged is False
        np.testing.assert_array_equal(expert(obs), load_expert("point-mass")(obs))
        np.testing.assert_array_equal(expert(obs[:1]), load_expert("point-mass")(obs[:1]))
    with ExpertProcess("pixel-point", timeout=60) as expert:
        assert expert.uses_privileged is True


def test_a_hung_expert_and_what_it_started_are_killed(experts, tmp_path):
    expert = open_expert(f"{experts}:hangs", timeout=2)
    start = time.monotonic()
    with pytest.raises(
        UserError,
        match=rf"--expert {experts}:hangs: no answer within 2 s .*process {expert.pid} was killed",
    ):
        expert(np.zeros((3, 2), np.float32))
    assert time.monotonic() - start < 30
    pid, grandchild = map(int, (tmp_path / "pids").read_text().split())
    assert pid == expert.pid
    deadline = time.monotonic() + 5
    while (alive(pid) or alive(grandchild)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(pid) and not alive(grandchild)
    with pytest.raises(UserError, match="stopped earlier"):
        expert(np.zeros((3, 2), np.float32))


def test_a_crash_is_reported_with_the_expert_and_the_signal(experts):
    expert = open_expert(f"{experts}:segfaults", timeout=30)
    with pytest.raises(
        UserError,
        match=rf"--expert {experts}:segfaults: the expert's process died "
        r"\(killed by SIGSEGV\) while labelling 2 inputs",
    ):
        expert(np.zeros((2, 2), np.float32))
    assert not alive(expert.pid)


def test_an_exception_names_the_expert_and_the_process_serves_on(experts):
    checked = CheckedExpert(
        open_expert(f"{experts}:flaky", timeout=30), _box(), spec=f"{experts}:flaky"
    )
    with pytest.raises(
        UserError, match=f"--expert {experts}:flaky: raised RuntimeError: first call fails"
    ):
        checked(np.ones((2, 2), np.float32))
    np.testing.assert_array_equal(
        checked(np.ones((2, 2), np.float32)), -np.ones((2, 2), np.float32)
    )
    checked.close()


def test_a_load_error_names_the_expert():
    with pytest.raises(
        UserError, match=r"--expert sb3:nope\.zip: nope\.zip: no such Stable-Baselines3 model file"
    ):
        assert open_expert("sb3:nope.zip", timeout=30).uses_privileged is None
    with pytest.raises(UserError, match="--expert 'no-such-expert': not a built-in"):
        open_expert("no-such-expert", timeout=30)


def test_the_child_dies_with_its_parent(experts, tmp_path):
    script = (
        f"import numpy as np, os, sys\nfrom dadagger.experts import open_expert\n"
        f"e = open_expert({str(experts) + ':hangs'!r}, timeout=600)\n"
        "import threading; threading.Timer(2, lambda: os._exit(0)).start()\n"
        "e(np.zeros((1, 2), np.float32))\n"
    )
    subprocess.run([sys.executable, "-c", script], timeout=120, check=True)
    pid, grandchild = map(int, (tmp_path / "pids").read_text().split())
    deadline = time.monotonic() + 5
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(pid)
    os.kill(grandchild, 9)  # the grandchild is the expert's own; the kernel only stops the child


def test_an_in_process_expert_has_no_time_limit():
    with pytest.raises(ValueError, match="open_expert"):
        CheckedExpert(load_expert("point-mass"), _box(), spec="point-mass", timeout=5)
    expert = open_expert("point-mass", timeout=None)  # the remote expert's way: here, no limit
    assert not isinstance(expert, ExpertProcess)


def _box():
    import gymnasium as gym

    return gym.spaces.Box(-1, 1, (2,), np.float32)
