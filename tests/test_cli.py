"""The command line end to end on a tiny env, and one clear message per bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

BIN = [sys.executable, "-m", "dadagger.cli"]
TINY = ["--env", "dadagger/PointMass-v0", "--expert", "point-mass", "--iterations", "2",
        "--initial-episodes", "1", "--rollout-episodes", "1", "--eval-episodes", "2",
        "--set", "epochs=2", "--set", "hidden=[8]", "--quiet"]


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*BIN, *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def test_run_end_to_end_then_resume_does_nothing(tmp_path):
    out = tmp_path / "run"
    done = cli("run", *TINY, "--out", str(out))
    assert done.returncode == 0, done.stderr
    for name in ("config.json", "metrics.csv", "dataset.h5", "state.json", "checkpoints/iter_0002.pt"):
        assert (out / name).exists(), name
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["iterations"] == 2 and cfg["hidden"] == [8]
    lines = (out / "metrics.csv").read_text().splitlines()
    assert len(lines) == 1 + 3
    stamp = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name != ".lock"}
    again = cli("run", "--out", str(out), "--resume", "--quiet")
    assert again.returncode == 0, again.stderr
    assert stamp == {p: p.stat().st_mtime_ns for p in stamp}
    tested = cli("run", "--out", str(out), "--resume", "--quiet", "--set", "test_episodes=2")
    assert tested.returncode == 0, tested.stderr
    assert len(json.loads((out / "test.json").read_text())["returns"]) == 2
    assert (out / "metrics.csv").read_text().splitlines() == lines  # the past is unchanged
    refused = cli("run", "--out", str(out), "--resume", "--quiet", "--set", "alpha=0.5")
    assert refused.returncode != 0 and "alpha" in refused.stderr and "test_episodes" in refused.stderr


def test_checkpoints_load_with_weights_only(tmp_path):
    import torch

    assert cli("run", *TINY, "--out", str(tmp_path)).returncode == 0
    state = torch.load(tmp_path / "checkpoints" / "iter_0001.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())


BAD = [
    (["--alpha", "0"], "alpha must be in (0, 1]"),
    (["--alpha", "1.5"], "alpha must be in (0, 1]"),
    (["--members", "1"], "members (M) must be >= 2"),
    (["--env", "NoSuchEnv-v9"], "--env 'NoSuchEnv-v9'"),
    (["--expert", "no-such-expert"], "--expert 'no-such-expert'"),
    (["--expert", "missing_file.py:act"], "not found"),
    (["--method", "best"], "method must be one of"),
    (["--set", "nosuchkey=1"], "unknown key(s) nosuchkey"),
    (["--set", "epochs=\"many\""], "epochs must be int"),
]


@pytest.mark.parametrize("args, message", BAD)
def test_bad_options_stop_with_one_clear_message(tmp_path, args, message):
    out = tmp_path / "run"
    done = cli("run", *TINY, *args, "--out", str(out))
    assert done.returncode == 2
    assert message in done.stderr and "Traceback" not in done.stderr
    assert not (out / "config.json").exists() and not (out / "dataset.h5").exists()


EXPERTS = {
    "wrong_shape": "import numpy as np\ndef act(obs):\n    return np.zeros(3)\n",
    "nan": "import numpy as np\ndef act(obs):\n    return np.array([np.nan, 0.0])\n",
    "raises": "def act(obs):\n    raise RuntimeError('planner crashed')\n",
}
MESSAGES = {"wrong_shape": "shape", "nan": "NaN", "raises": "RuntimeError: planner crashed"}


@pytest.mark.parametrize("kind", sorted(EXPERTS))
def test_bad_expert_answers_stop_before_anything_is_written(tmp_path, kind):
    path = tmp_path / f"{kind}.py"
    path.write_text(EXPERTS[kind])
    out = tmp_path / "run"
    done = cli("run", *TINY[4:], "--env", "dadagger/PointMass-v0", "--expert", f"{path}:act", "--out", str(out))
    assert done.returncode == 2, done.stderr
    assert MESSAGES[kind] in done.stderr and "Traceback" not in done.stderr
    assert not (out / "config.json").exists() and not (out / "dataset.h5").exists()


def test_unsupported_action_space_is_refused(tmp_path):
    path = tmp_path / "envmod.py"
    path.write_text(
        "import gymnasium as gym, numpy as np\n"
        "class E(gym.Env):\n"
        "    observation_space = gym.spaces.Box(-1, 1, (2,))\n"
        "    action_space = gym.spaces.MultiBinary(3)\n"
        "    def reset(self, *, seed=None, options=None):\n"
        "        return np.zeros(2, np.float32), {}\n"
        "gym.register('test/MB-v0', entry_point=E)\n"
        "def act(obs):\n    return np.zeros(3)\n")
    done = cli("run", *TINY[4:], "--env", "test/MB-v0", "--expert", f"{path}:act", "--out", str(tmp_path / "r"))
    # the env is registered by importing the expert module, which the run loads first
    assert done.returncode == 2 and "unsupported action space MultiBinary" in done.stderr, done.stderr


def test_expert_eval_json():
    done = cli("expert", "eval", "--env", "dadagger/PointMass-v0", "--expert", "point-mass",
               "--episodes", "3", "--seed", "1000", "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["episodes"] == 3 and set(report) >= {"return_mean", "return_std", "success_rate"}


def test_help_documents_every_option():
    text = cli("run", "--help").stdout
    for flag in ("--method", "--uncertainty", "--members", "--alpha", "--iterations", "--initial-episodes",
                 "--rollout-episodes", "--eval-episodes", "--seed", "--out", "--config", "--resume"):
        assert flag in text
