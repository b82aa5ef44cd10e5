"""Crashes at any point lose no paid label and double none; damaged input fails clearly."""

import json
import os
import signal
import subprocess
import sys

import pytest

from dadagger.data import DatasetStore
from dadagger.rundir import RunDir

EXPERT = '''
import os, signal
import numpy as np

class Logged:
    """Point-mass expert that logs every batch size; can kill its own process mid-batch."""
    uses_privileged = False
    calls = 0

    def __call__(self, inputs):
        Logged.calls += 1
        with open(os.environ["EXPERT_LOG"], "a") as f:
            f.write(f"{len(inputs)}\\n")
        if os.environ.get("KILL_IN_EXPERT") == str(Logged.calls):
            os.kill(os.getpid(), signal.SIGKILL)
        return np.clip(-2.5 * inputs, -1, 1)
'''
ARGS = ["--env", "dadagger/PointMass-v0", "--iterations", "3", "--initial-episodes", "1",
        "--rollout-episodes", "2", "--eval-episodes", "2", "--alpha", "0.3", "--members", "4",
        "--set", "epochs=3", "--set", "hidden=[16]", "--set", "act=\"sample\"", "--quiet"]


def _run(tmp_path, out, env_extra=None, resume=False):
    env = os.environ | {"EXPERT_LOG": str(tmp_path / f"{out}.log")} | (env_extra or {})
    args = ARGS + ["--expert", f"{tmp_path / 'expert.py'}:Logged", "--out", str(tmp_path / out)]
    return subprocess.run([sys.executable, "-m", "dadagger.cli", "run", *args, *(["--resume"] if resume else [])],
                          env=env, capture_output=True, text=True, timeout=180)


def _outcome(path):
    rows = (path / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    keep = [i for i, name in enumerate(header) if not name.endswith("_seconds")]
    metrics = [[r.split(",")[i] for i in keep] for r in rows]
    return metrics, DatasetStore(path / "dataset.h5").checksum()


def _asked(tmp_path, out):
    log = tmp_path / f"{out}.log"
    return sum(int(x) for x in log.read_text().split()) if log.exists() else 0


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("ref")
    (tmp_path / "expert.py").write_text(EXPERT)
    done = _run(tmp_path, "ref")
    assert done.returncode == 0, done.stderr
    return _outcome(tmp_path / "ref"), _asked(tmp_path, "ref")


# (crash, labels legitimately lost: asked again on resume)
CRASHES = [
    ({"DADAGGER_CRASH_AT": "drive:3"}, False),       # during a roll-out of the learner
    ({"KILL_IN_EXPERT": "33"}, True),                # inside the expert's batch for iteration 1
    ({"DADAGGER_CRASH_AT": "write:2"}, True),        # after writing the new dataset file, before the rename
    ({"DADAGGER_CRASH_AT": "fit:2"}, False),         # during iteration 1's fit: its labels are on disk
    ({"DADAGGER_CRASH_AT": "commit:3"}, False),      # after iteration 2's checkpoint, before its commit
]


@pytest.mark.parametrize("crash, lost", CRASHES, ids=[next(iter(c)) + "=" + next(iter(c.values())) for c, _ in CRASHES])
def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path, reference, crash, lost):
    (tmp_path / "expert.py").write_text(EXPERT)
    killed = _run(tmp_path, "run", crash)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    resumed = _run(tmp_path, "run", resume=True)
    assert resumed.returncode == 0, resumed.stderr
    (ref_metrics, ref_data), ref_asked = reference
    metrics, data = _outcome(tmp_path / "run")
    assert metrics == ref_metrics and data == ref_data
    asked = _asked(tmp_path, "run")
    assert (asked > ref_asked) if lost else (asked == ref_asked)  # paid labels are never asked again
    verify = subprocess.run([sys.executable, "-m", "dadagger.cli", "verify", str(tmp_path / "run")],
                            capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout


def _finished(tmp_path):
    (tmp_path / "expert.py").write_text(EXPERT)
    assert _run(tmp_path, "run").returncode == 0
    return tmp_path / "run"


def _snapshot(path):
    return {p.relative_to(path): p.read_bytes() for p in path.rglob("*") if p.is_file() and p.name != ".lock"}


def test_second_process_on_a_run_directory_stops_at_once(tmp_path):
    holder = RunDir(tmp_path / "run")
    try:
        done = _run(tmp_path, "run")
        assert done.returncode == 2 and "another dadagger process" in done.stderr
    finally:
        holder.close()


@pytest.mark.parametrize("damage, message", [
    (lambda p: (p / "dataset.h5").write_bytes((p / "dataset.h5").read_bytes()[:5000]), "dataset.h5: damaged"),
    (lambda p: (p / "checkpoints" / "iter_0003.pt").write_bytes(b"junk"), "iter_0003.pt: checkpoint does not match"),
    (lambda p: (p / "state.json").write_text("{"), "state.json: damaged"),
])
def test_damaged_run_files_give_one_message_and_stay_as_they_were(tmp_path, damage, message):
    path = _finished(tmp_path)
    damage(path)
    before = _snapshot(path)
    done = _run(tmp_path, "run", resume=True)
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert _snapshot(path) == before
    verify = subprocess.run([sys.executable, "-m", "dadagger.cli", "verify", str(path)], capture_output=True, text=True)
    assert verify.returncode == 1 and "problem:" in verify.stdout


@pytest.mark.parametrize("text, message", [
    ("alpha: 0.2\nnot_a_key: 3\n", "unknown key(s) not_a_key"),
    ("alpha: fast\n", "alpha must be float"),
    ("members: [1, 2]\n", "members must be int"),
    ("alpha: [0.2\n", "cannot parse"),
])
def test_bad_config_file_names_the_file(tmp_path, text, message):
    (tmp_path / "cfg.yaml").write_text(text)
    done = subprocess.run([sys.executable, "-m", "dadagger.cli", "run", "--config", str(tmp_path / "cfg.yaml"),
                           "--out", str(tmp_path / "run"), "--quiet"], capture_output=True, text=True)
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert "cfg.yaml" in done.stderr or "config" in done.stderr
    assert not (tmp_path / "run" / "config.json").exists()


def test_hanging_expert_times_out(tmp_path):
    (tmp_path / "slow.py").write_text("import time\ndef act(obs):\n    time.sleep(60)\n")
    done = subprocess.run([sys.executable, "-m", "dadagger.cli", "run", "--expert", f"{tmp_path / 'slow.py'}:act",
                           "--set", "expert_timeout=1", "--out", str(tmp_path / "run"), "--quiet"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "no answer within 1 s" in done.stderr, done.stderr
    assert not (tmp_path / "run" / "dataset.h5").exists()
