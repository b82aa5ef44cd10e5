"""Crashes at any point lose no paid label and double none; damaged input fails clearly."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from dadagger.storage.data import DatasetStore, content_sha256
from dadagger.storage.rundir import RunDir
from dadagger.storage.verify import verify
from tests.test_data import write_old_dataset

EXPERT = '''
import os, signal, time
import numpy as np

class Logged:
    """Point-mass expert that logs every batch size; can kill its own process or hang mid-batch."""
    uses_privileged = False
    calls = 0

    def __call__(self, inputs):
        Logged.calls += 1
        with open(os.environ["EXPERT_LOG"], "a") as f:
            f.write(f"{len(inputs)}\\n")
        if os.environ.get("KILL_IN_EXPERT") == str(Logged.calls):
            os.kill(os.getpid(), signal.SIGKILL)
        if os.environ.get("HANG_IN_EXPERT") == str(Logged.calls):
            with open(os.environ["EXPERT_PID"], "w") as f:
                f.write(str(os.getpid()))
            time.sleep(3600)
        return np.clip(-2.5 * inputs, -1, 1)
'''
ARGS = [
    "--env",
    "dadagger/PointMass-v0",
    "--iterations",
    "3",
    "--initial-episodes",
    "1",
    "--rollout-episodes",
    "2",
    "--eval-episodes",
    "2",
    "--alpha",
    "0.3",
    "--members",
    "4",
    "--epochs",
    "3",
    "--hidden",
    "16",
    "--act",
    "sample",
    "--oneshot-labels",  # refits inside iterations 0-2: a crash loses none and doubles none
    "20",
    "45",
    "60",
    "--quiet",
]


def _run(tmp_path, out, env_extra=None, resume=False, extra=()):
    env = os.environ | {"EXPERT_LOG": str(tmp_path / f"{out}.log")} | (env_extra or {})
    args = [
        *ARGS,
        "--expert",
        f"{tmp_path / 'expert.py'}:Logged",
        "--out",
        str(tmp_path / out),
        *extra,
    ]
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "dadagger.interfaces.cli",
            "run",
            *args,
            *(["--resume"] if resume else []),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )


def _outcome(path):
    rows = (path / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    keep = [i for i, name in enumerate(header) if not name.endswith("_seconds")]
    metrics = [[r.split(",")[i] for i in keep] for r in rows]
    shots = [
        {k: v for k, v in s.items() if k != "seconds"}
        for s in json.loads((path / "shots.json").read_text())
    ]
    return metrics, DatasetStore(path / "dataset").checksum(), shots


def _asked(tmp_path, out):
    log = tmp_path / f"{out}.log"
    return sum(int(x) for x in log.read_text().split()) if log.exists() else 0


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("ref")
    (tmp_path / "expert.py").write_text(EXPERT)
    done = _run(tmp_path, "ref")
    assert done.returncode == 0, done.stderr
    return _outcome(tmp_path / "ref"), _asked(tmp_path, "ref"), tmp_path / "ref"


# (crash, labels legitimately lost: asked again on resume)
CRASHES = [
    ({"DADAGGER_CRASH_AT": "drive:3"}, False),  # during a roll-out of the learner
    ({"KILL_IN_EXPERT": "33"}, True),  # the expert's process, in its batch for iteration 1
    (
        {"DADAGGER_CRASH_AT": "write:2"},
        True,
    ),  # after writing iteration 1's segment, before its rename
    ({"DADAGGER_CRASH_AT": "fit:2"}, False),  # during iteration 1's fit: its labels are on disk
    ({"DADAGGER_CRASH_AT": "commit:3"}, False),  # after iteration 2's checkpoint, before its commit
    ({"DADAGGER_CRASH_AT": "state:4"}, False),  # the last row in metrics.csv, not in state.json
]


@pytest.mark.parametrize(
    "crash, lost", CRASHES, ids=[next(iter(c)) + "=" + next(iter(c.values())) for c, _ in CRASHES]
)
def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path, reference, crash, lost):
    (tmp_path / "expert.py").write_text(EXPERT)
    killed = _run(tmp_path, "run", crash)
    if "KILL_IN_EXPERT" in crash:  # the expert runs in a child process: the run reports its death
        assert (
            killed.returncode == 2
            and "the expert's process died (killed by SIGKILL)" in killed.stderr
        )
    else:
        assert killed.returncode == -signal.SIGKILL, killed.stderr
    resumed = _run(tmp_path, "run", resume=True)
    assert resumed.returncode == 0, resumed.stderr
    (ref_metrics, ref_data, ref_shots), ref_asked, _ = reference
    metrics, data, shots = _outcome(tmp_path / "run")
    assert metrics == ref_metrics and data == ref_data and shots == ref_shots
    asked = _asked(tmp_path, "run")
    assert (
        (asked > ref_asked) if lost else (asked == ref_asked)
    )  # paid labels are never asked again
    verify = subprocess.run(
        [sys.executable, "-m", "dadagger.interfaces.cli", "verify", str(tmp_path / "run")],
        capture_output=True,
        text=True,
    )
    assert verify.returncode == 0, verify.stdout


def _as_old_version(path) -> None:
    """Make ``path`` a run directory as versions before segments left it: one ``dataset.h5``
    (written as they wrote it) and state.json's checksum of the old kind."""
    store = DatasetStore(path / "dataset")
    columns = {name: store[name] for name in store.columns}
    shutil.rmtree(path / "dataset")
    write_old_dataset(path / "dataset.h5", columns)
    state = json.loads((path / "state.json").read_text())
    n = state["dataset_rows"]
    state["dataset_sha256"] = content_sha256({k: v[:n] for k, v in columns.items()})
    (path / "state.json").write_text(json.dumps(state))


def _columns_sha256(path) -> str:
    """The dataset's contents, whatever its layout."""
    store = DatasetStore(path / "dataset")
    return content_sha256({name: store[name] for name in store.columns})


# killed in iteration 1's roll-out: the dataset ends where state.json does; killed before
# iteration 2's commit: its paid labels are in dataset.h5 beyond state.json's rows
@pytest.mark.parametrize("crash", ["drive:9", "commit:3"])
def test_a_run_directory_of_the_single_file_version_resumes(tmp_path, reference, crash):
    (tmp_path / "expert.py").write_text(EXPERT)
    assert _run(tmp_path, "run", {"DADAGGER_CRASH_AT": crash}).returncode == -signal.SIGKILL
    path = tmp_path / "run"
    assert json.loads((path / "state.json").read_text())["completed"] == (
        0 if crash == "drive:9" else 1
    )
    _as_old_version(path)
    resumed = _run(tmp_path, "run", resume=True)
    assert resumed.returncode == 0, resumed.stderr
    (ref_metrics, _, _), ref_asked, ref_path = reference
    assert _outcome(path)[0] == ref_metrics and _asked(tmp_path, "run") == ref_asked
    assert _columns_sha256(path) == _columns_sha256(ref_path)
    assert (path / "dataset.h5").exists() and (path / "dataset" / "part-000001.h5").exists()
    assert verify(path) == []


def _finished(tmp_path):
    (tmp_path / "expert.py").write_text(EXPERT)
    assert _run(tmp_path, "run").returncode == 0
    return tmp_path / "run"


def _snapshot(path):
    return {
        p.relative_to(path): p.read_bytes()
        for p in path.rglob("*")
        if p.is_file() and p.name != ".lock"
    }


def test_second_process_on_a_run_directory_stops_at_once(tmp_path):
    holder = RunDir(tmp_path / "run")
    try:
        done = _run(tmp_path, "run")
        assert done.returncode == 2 and "another dadagger process" in done.stderr
    finally:
        holder.close()


def _rewrite_a_row(path: Path) -> None:
    """A committed segment changed in place with valid chunks (no structure check sees it)."""
    with h5py.File(path / "dataset" / "part-000002.h5", "r+") as f:
        f["obs"][0] = f["obs"][0] + 1


@pytest.mark.parametrize(
    "damage, message",
    [
        (
            lambda p: (p / "dataset" / "part-000003.h5").write_bytes(
                (p / "dataset" / "part-000003.h5").read_bytes()[:5000]
            ),
            "part-000003.h5: damaged",
        ),
        (lambda p: (p / "dataset" / "part-000001.h5").unlink(), "part-000001.h5: segment missing"),
        (_rewrite_a_row, "part-000002.h5: contents do not match"),
        (
            lambda p: (
                _as_old_version(p),
                (p / "dataset.h5").write_bytes((p / "dataset.h5").read_bytes()[:3000]),
            ),
            "dataset.h5: damaged",
        ),
        (
            lambda p: (p / "checkpoints" / "iter_0003.pt").write_bytes(b"junk"),
            "iter_0003.pt: checkpoint does not match",
        ),
        (lambda p: (p / "state.json").write_text("{"), "state.json: damaged"),
    ],
)
def test_damaged_run_files_give_one_message_and_stay_as_they_were(tmp_path, damage, message):
    path = _finished(tmp_path)
    damage(path)
    before = _snapshot(path)
    done = _run(tmp_path, "run", resume=True)
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr, (
        done.stderr
    )
    assert _snapshot(path) == before
    verify = subprocess.run(
        [sys.executable, "-m", "dadagger.interfaces.cli", "verify", str(path)],
        capture_output=True,
        text=True,
    )
    assert verify.returncode == 1 and "problem:" in verify.stdout


@pytest.mark.parametrize(
    "text, message",
    [
        ("alpha: 0.2\nnot_a_key: 3\n", "unknown key(s) not_a_key"),
        ("alpha: fast\n", "alpha must be a finite number"),
        ("members: [1, 2]\n", "members must be int"),
        ("alpha: [0.2\n", "cannot parse"),
    ],
)
def test_bad_config_file_names_the_file(tmp_path, text, message):
    (tmp_path / "cfg.yaml").write_text(text)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "dadagger.interfaces.cli",
            "run",
            "--config",
            str(tmp_path / "cfg.yaml"),
            "--out",
            str(tmp_path / "run"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    named = f"--config {tmp_path / 'cfg.yaml'}: "
    assert done.returncode == 2 and named in done.stderr, done.stderr
    assert message in done.stderr, done.stderr
    assert not (tmp_path / "run").exists()


def test_a_bad_flag_beside_a_good_config_file_is_not_blamed_on_the_file(tmp_path, capsys):
    from dadagger.interfaces.cli import main

    (tmp_path / "cfg.yaml").write_text("alpha: 0.2\n")
    args = [
        "run",
        "--config",
        str(tmp_path / "cfg.yaml"),
        "--alpha",
        "7",
        "--out",
        str(tmp_path / "r"),
    ]
    with pytest.raises(SystemExit) as stop:
        main(args)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "alpha must be in (0, 1], got 7.0" in err, err
    assert "cfg.yaml" not in err


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie is dead
    except FileNotFoundError:
        return False


def _gone(pid: int, within: float = 5.0) -> bool:
    deadline = time.monotonic() + within
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not _alive(pid)


@pytest.mark.parametrize("stop", ["timeout", "parent killed"])
def test_hung_expert_is_stopped_and_the_run_resumes_as_if_uninterrupted(tmp_path, reference, stop):
    """The expert hangs in iteration 1's batch: the run gives up after expert_timeout and kills
    it, or the run itself is killed while waiting; either way the expert's process is gone and
    the resumed run (with a patient expert_timeout, which may change on resume) ends as the
    uninterrupted one."""
    (tmp_path / "expert.py").write_text(EXPERT)
    hang = {"HANG_IN_EXPERT": "33", "EXPERT_PID": str(tmp_path / "expert.pid")}
    if stop == "timeout":
        hung = _run(tmp_path, "run", hang, extra=["--expert-timeout", "2"])
        assert hung.returncode == 2 and "no answer within 2 s (expert_timeout)" in hung.stderr, (
            hung.stderr
        )
        assert "was killed" in hung.stderr and "Traceback" not in hung.stderr
    else:  # killed from outside once the expert hangs: its process must not live on
        env = os.environ | {"EXPERT_LOG": str(tmp_path / "run.log")} | hang
        args = [
            *ARGS,
            "--expert",
            f"{tmp_path / 'expert.py'}:Logged",
            "--out",
            str(tmp_path / "run"),
        ]
        run = subprocess.Popen(
            [sys.executable, "-m", "dadagger.interfaces.cli", "run", *args],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 120
        while (
            not (tmp_path / "expert.pid").exists()
            and run.poll() is None
            and time.monotonic() < deadline
        ):
            time.sleep(0.05)
        run.kill()
        assert run.wait() == -signal.SIGKILL
    assert _gone(int((tmp_path / "expert.pid").read_text()))
    resumed = _run(tmp_path, "run", resume=True, extra=["--expert-timeout", "30"])
    assert resumed.returncode == 0, resumed.stderr
    ref_outcome, ref_asked, _ = reference
    assert _outcome(tmp_path / "run") == ref_outcome
    assert _asked(tmp_path, "run") == ref_asked + int(
        (tmp_path / "run.log").read_text().split()[32]
    )
    assert json.loads((tmp_path / "run" / "config.json").read_text())["expert_timeout"] == 30.0
