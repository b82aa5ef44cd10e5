"""die_with_parent: the one way a sweep's worker and an expert's process end with their parent."""

import subprocess
import sys
import time

import pytest

from tests.test_expert_process import alive

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's"
)

# the middle process starts a grandchild that calls die_with_parent, then is SIGKILLed
MIDDLE = """
import os, subprocess, sys
child = subprocess.Popen([sys.executable, "-c",
    "import os, sys, time\\n"
    "from dadagger.children import die_with_parent\\n"
    "die_with_parent(int(sys.argv[1]))\\n"
    "print(os.getpid(), flush=True)\\n"
    "time.sleep(600)\\n", str(os.getpid())],
    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
print(child.stdout.readline().strip(), flush=True)
os.kill(os.getpid(), 9)
"""


def test_a_child_is_killed_with_its_parent():
    middle = subprocess.run(
        [sys.executable, "-c", MIDDLE], capture_output=True, text=True, timeout=120
    )
    assert middle.returncode == -9, middle.stderr
    pid = int(middle.stdout.split()[0])
    deadline = time.monotonic() + 10
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(pid)


def test_a_child_whose_parent_is_already_gone_exits():
    gone = subprocess.run(
        [
            sys.executable,
            "-c",
            "from dadagger.children import die_with_parent\ndie_with_parent(1)\nprint('alive')",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert gone.returncode == 1 and "alive" not in gone.stdout


def test_a_sweep_worker_and_an_experts_process_use_it():
    from dadagger.children import die_with_parent
    from dadagger.experiments import sweep
    from dadagger.experts import process

    assert sweep.die_with_parent is die_with_parent and process.die_with_parent is die_with_parent
