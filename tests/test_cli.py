"""The command line: every config key a typed flag that reaches the config, --config and flags
composed, the run end to end, and one clear message per bad input with nothing left behind."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

import pytest

from dadagger.config import RunConfig, hint_alternatives
from dadagger.errors import UserError
from dadagger.interfaces.cli import main

BIN = [sys.executable, "-m", "dadagger.interfaces.cli"]
TINY = [
    "--env",
    "dadagger/PointMass-v0",
    "--expert",
    "point-mass",
    "--iterations",
    "2",
    "--initial-episodes",
    "1",
    "--rollout-episodes",
    "1",
    "--eval-episodes",
    "2",
    "--epochs",
    "2",
    "--hidden",
    "8",
    "--quiet",
]


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*BIN, *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def invoke(capsys, *args: str) -> tuple[int, str, str]:
    """``dadagger ARGS`` in this process: (exit code, stdout, stderr)."""
    with pytest.raises(SystemExit) as stop:
        main(list(args))
    captured = capsys.readouterr()
    return stop.value.code, captured.out, captured.err


@pytest.fixture
def captured(monkeypatch):
    """`dadagger run` parses and resolves its config, but the loop is not run: the config is
    kept."""
    seen: dict[str, Any] = {}

    def fake_run(cfg, out, *, resume=False, progress=True):
        seen.update(cfg=cfg, out=out, resume=resume)
        return type("R", (), {"metrics": [], "best_iteration": None})()

    monkeypatch.setattr("dadagger.algorithm.loop.run", fake_run)
    return seen


# --- flags reach the config -------------------------------------------------------------------


def _other_value(name: str, hint: Any, default: Any) -> tuple[list[str], Any]:
    """A value other than the default and the command-line words that say it."""
    kind = next(o for o in hint_alternatives(hint) if o is not type(None))
    flag = "--" + name.replace("_", "-")
    if kind is bool:
        return [f"--no-{name.replace('_', '-')}" if default else flag], not default
    if get_origin(kind) is Literal:
        choice = next(c for c in get_args(kind) if c != default)
        return [flag, choice], choice
    if kind is int:
        value = 3 if not isinstance(default, int) else default + 1  # None or "auto": a number
    elif kind is float:
        value = 0.5 if default is None else default + 0.25
    elif kind is dict or get_origin(kind) is dict:
        return [flag, "a=1", "b=true"], {"a": 1, "b": True}
    elif kind is list or get_origin(kind) is list:
        item = (get_args(kind) or (str,))[0]
        value = [3, 4] if item is int else ["csv", "tensorboard"]
        return [flag, *map(str, value)], value  # the natural form: --hidden 3 4
    else:
        value = f"{default or 'x'}-other"
    return [flag, str(value)], value


FIELDS = {f.name: f for f in dataclasses.fields(RunConfig)}
HINTS = get_type_hints(RunConfig)


@pytest.mark.parametrize("name", list(FIELDS))
def test_every_config_key_is_a_flag_that_reaches_the_config(capsys, captured, tmp_path, name):
    f = FIELDS[name]
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    words, value = _other_value(name, HINTS[name], default)
    try:
        expected: RunConfig | str = RunConfig(**{name: value})
    except UserError as exc:  # a value the config refuses: the flag gets the same message
        expected = str(exc)
    code, _, err = invoke(capsys, "run", *words, "--out", str(tmp_path / "run"), "--quiet")
    if isinstance(expected, str):
        assert code == 2 and expected in err
    else:
        assert code == 0, err
        assert captured["cfg"] == expected and getattr(captured["cfg"], name) == getattr(
            expected, name
        )


def test_flags_parse_natural_and_json_forms(capsys, captured, tmp_path):
    code, _, err = invoke(
        capsys,
        "run",
        "--hidden",
        "64",
        "32",
        "--cnn-channels",
        "[4, 8, 8, 16]",
        "--env-kwargs",
        '{"max_episode_steps": 9}',
        "--threshold",
        "none",
        "--method",
        "threshold",
        "--threshold",
        "0.25",
        "--max-episode-steps",
        "7",
        "--no-normalize-obs",
        "--alpha",
        "1",
        "--out",
        str(tmp_path / "r"),
    )
    assert code == 0, err
    cfg = captured["cfg"]
    assert (
        cfg.hidden == [64, 32]
        and cfg.cnn_channels == [4, 8, 8, 16]
        and cfg.env_kwargs == {"max_episode_steps": 9}
    )
    assert cfg.threshold == 0.25 and cfg.max_episode_steps == 7 and cfg.normalize_obs is False
    assert cfg.alpha == 1.0 and isinstance(cfg.alpha, float)
    code, _, err = invoke(
        capsys,
        "run",
        "--hidden",
        "5,6",
        "--max-episode-steps",
        "none",
        "--out",
        str(tmp_path / "r"),
    )
    assert (
        code == 0 and captured["cfg"].hidden == [5, 6] and captured["cfg"].max_episode_steps is None
    )


def test_config_file_and_flags_compose_and_flags_win(capsys, captured, tmp_path):
    (tmp_path / "cfg.yaml").write_text("alpha: 0.3\nmembers: 4\nepochs: 7\nhidden: [16, 16]\n")
    code, _, err = invoke(
        capsys,
        "run",
        "--config",
        str(tmp_path / "cfg.yaml"),
        "--alpha",
        "0.5",
        "--hidden",
        "8",
        "--out",
        str(tmp_path / "r"),
    )
    assert code == 0, err
    cfg = captured["cfg"]
    assert (cfg.alpha, cfg.members, cfg.epochs, cfg.hidden) == (0.5, 4, 7, [8])
    (tmp_path / "cfg.toml").write_text('act = "sample"\nseed = 3\n')
    code, _, err = invoke(
        capsys, "run", "--config", str(tmp_path / "cfg.toml"), "--out", str(tmp_path / "r")
    )
    assert code == 0 and (captured["cfg"].act, captured["cfg"].seed) == ("sample", 3)


def test_the_retired_set_form_is_one_line_naming_the_flags(capsys, captured, tmp_path):
    code, _, err = invoke(
        capsys,
        "run",
        "--set",
        "epochs=3",
        "--set",
        'act="sample"',
        "--set",
        "hidden=[8, 8]",
        "--set",
        "normalize_obs=false",
        "--set",
        'env_kwargs={"a": 1}',
        "--out",
        str(tmp_path / "r"),
    )
    assert code == 2 and "cfg" not in captured and not (tmp_path / "r").exists()
    assert err == (
        "error: --set is retired: give --epochs 3 --act sample --hidden 8 8 --no-normalize-obs "
        """--env-kwargs '{"a": 1}' instead (dadagger run --help)\n"""
    )
    code, _, err = invoke(capsys, "run", "--epochs", "3", "--set", "nosuchkey=1")
    assert code == 2 and err == (
        "error: --set is retired: give each config key as its own flag, e.g. --epochs 3 instead "
        "of --set epochs=3 (dadagger run --help lists them)\n"
    )


def test_help_shows_every_key_with_its_type_choices_and_default():
    text = cli("run", "--help").stdout
    for name, hint in HINTS.items():
        assert "--" + name.replace("_", "-") in text, name
        kind = next(o for o in hint_alternatives(hint) if o is not type(None))
        if get_origin(kind) is Literal:
            assert "{" + ",".join(get_args(kind)) + "}" in text, name
    assert "--alpha FLOAT" in text and "--hidden INT ..." in text and "[default: 0.1]" in text
    assert "--threshold FLOAT|none" in text and "--normalize-obs / --no-normalize-obs" in text
    assert "--set" not in text  # retired: it only says what replaces it


# --- end to end -------------------------------------------------------------------------------


def test_run_end_to_end_then_resume_does_nothing(tmp_path):
    out = tmp_path / "run"
    done = cli("run", *TINY, "--out", str(out))
    assert done.returncode == 0, done.stderr
    for name in (
        "config.json",
        "metrics.csv",
        "dataset/part-000000.h5",
        "state.json",
        "checkpoints/iter_0002.pt",
    ):
        assert (out / name).exists(), name
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["iterations"] == 2 and cfg["hidden"] == [8]
    lines = (out / "metrics.csv").read_text().splitlines()
    assert len(lines) == 1 + 3
    stamp = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name != ".lock"}
    again = cli("run", "--out", str(out), "--resume", "--quiet")
    assert again.returncode == 0, again.stderr
    assert stamp == {p: p.stat().st_mtime_ns for p in stamp}
    tested = cli("run", "--out", str(out), "--resume", "--quiet", "--test-episodes", "2")
    assert tested.returncode == 0, tested.stderr
    assert len(json.loads((out / "test.json").read_text())["returns"]) == 2
    assert (out / "metrics.csv").read_text().splitlines() == lines  # the past is unchanged
    refused = cli("run", "--out", str(out), "--resume", "--quiet", "--alpha", "0.5")
    assert (
        refused.returncode == 2 and "alpha" in refused.stderr and "test_episodes" in refused.stderr
    )
    shorter = cli("run", "--out", str(out), "--resume", "--quiet", "--iterations", "1")
    assert shorter.returncode == 2 and "already completed 2" in shorter.stderr


def test_checkpoints_load_with_weights_only(tmp_path):
    import torch

    assert cli("run", *TINY, "--out", str(tmp_path)).returncode == 0
    state = torch.load(tmp_path / "checkpoints" / "iter_0001.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())


EVAL_KEYS = ("env", "expert", "env_kwargs", "num_envs", "expert_timeout", "trust_pickle")


def test_expert_eval_takes_the_run_options_in_the_same_syntax(capsys, monkeypatch):
    seen: list[dict] = []
    monkeypatch.setattr(
        "dadagger.algorithm.evaluation.evaluate_expert",
        lambda env, expert, **kw: seen.append({"env": env, "expert": expert, **kw}) or {},
    )
    assert invoke(capsys, "expert", "eval")[0] == 0
    defaults = RunConfig()
    assert seen[-1] == {
        "env": defaults.env,
        "expert": defaults.expert,
        "episodes": 10,
        "seed": 0,
        "num_envs": defaults.num_envs,
        "env_kwargs": defaults.env_kwargs,
        "timeout": defaults.expert_timeout,
        "trust_pickle": defaults.trust_pickle,
    }
    for words in (["obs_size=48", "continuous=false"], ['{"obs_size": 48, "continuous": false}']):
        code, _, err = invoke(
            capsys,
            "expert",
            "eval",
            "--env",
            "dadagger/Chain-v0",
            "--env-kwargs",
            *words,
            "--num-envs",
            "2",
            "--expert-timeout",
            "5",
            "--trust-pickle",
        )
        assert code == 0, err
        assert seen[-1]["env_kwargs"] == {"obs_size": 48, "continuous": False}
        assert (seen[-1]["env"], seen[-1]["num_envs"], seen[-1]["timeout"]) == (
            "dadagger/Chain-v0",
            2,
            5.0,
        )
        assert seen[-1]["trust_pickle"] is True


def test_shared_options_are_declared_once():
    """`expert eval`'s env and expert options are `dadagger run`'s: the same help, default
    and metavar, from RunConfig's fields."""
    run_help, eval_help = cli("run", "--help").stdout, cli("expert", "eval", "--help").stdout

    def entry(text: str, name: str) -> str:
        flag = "--" + name.replace("_", "-")
        lines = text.splitlines()
        start = next(i for i, line in enumerate(lines) if line.strip().startswith(flag + " "))
        rest = [line.strip() for line in lines[start + 1 :]]
        end = next(i for i, line in enumerate(rest) if not line or line.startswith("--"))
        return " ".join([lines[start].split(None, 2)[-1], *rest[:end]])

    for name in EVAL_KEYS:
        assert entry(run_help, name) == entry(eval_help, name), name
        assert FIELDS[name].metadata["help"].split()[0] in entry(eval_help, name)


def test_expert_eval_json():
    done = cli(
        "expert",
        "eval",
        "--env",
        "dadagger/PointMass-v0",
        "--expert",
        "point-mass",
        "--episodes",
        "3",
        "--seed",
        "1000",
        "--json",
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["episodes"] == 3 and set(report) >= {"return_mean", "return_std", "success_rate"}


# --- bad input: one message naming the option, exit 2, no traceback, nothing left behind ------


def _files(tmp_path):
    (tmp_path / "afile").write_text("keep me")
    (tmp_path / "empty").mkdir()
    (tmp_path / "list.yaml").write_text("- 1\n")
    (tmp_path / "bad.yaml").write_text("alpha: [0.2\n")
    (tmp_path / "unknown.yaml").write_text("alpha: 0.2\nnot_a_key: 3\n")
    (tmp_path / "types.yaml").write_text("members: [1, 2]\n")


BAD_RUNS = [  # (args; {T} is the test's directory), words the one error line holds
    (["--out", "{T}/afile"], "--out {T}/afile: exists and is not a directory"),
    (["--out", "{T}/afile/run"], "exists and is not a directory"),
    (["--out", "{T}/empty", "--resume"], "--resume: {T}/empty holds no run to resume"),
    (["--out", "{T}/new/run", "--resume"], "holds no run to resume"),
    (["--env", "NoSuchEnv-v9"], "--env 'NoSuchEnv-v9'"),
    (
        ["--env-kwargs", "bogus=1"],
        "--env-kwargs {'bogus': 1}: dadagger/PointMass-v0 does not take them",
    ),
    (["--env-kwargs", "oops"], "Invalid value for '--env-kwargs': 'oops': expected KEY=VALUE"),
    (["--expert", "no-such-expert"], "--expert 'no-such-expert'"),
    (
        ["--expert", "{T}/missing.py:act"],
        "--expert '{T}/missing.py:act': file {T}/missing.py not found",
    ),
    (["--expert", "sb3:{T}/missing.zip"], "--expert sb3:{T}/missing.zip: {T}/missing.zip: no such"),
    (["--expert", "gaussian-pkl:{T}/missing.pkl"], "--expert gaussian-pkl:{T}/missing.pkl"),
    (["--method", "best"], "--method 'best'"),
    (["--act", "fast"], "Invalid value for '--act': 'fast' is not one of mean, sample"),
    (["--alpha", "abc"], "Invalid value for '--alpha': 'abc' is not a number"),
    (["--members", "2.5"], "Invalid value for '--members': '2.5' is not an integer"),
    (["--hidden", "8", "x"], "Invalid value for '--hidden': 'x' is not an integer"),
    (["--alpha", "nan"], "alpha must be a finite number, got nan"),
    (["--lr", "inf"], "lr must be a finite number"),
    (["--alpha", "-1"], "alpha must be in (0, 1]"),
    (["--alpha", "1.5"], "alpha must be in (0, 1]"),
    (["--members", "1"], "members (M) must be >= 2"),
    (["--epochs", "0"], "epochs must be >= 1, got 0"),
    (["--seed", "-1"], "seed must be >= 0, got -1"),
    (["--weight-decay", "-0.1"], "weight_decay must be >= 0"),
    (["--expert-timeout", "0"], "expert_timeout must be > 0"),
    (["--hidden", "0"], "hidden must be a list of positive integers"),
    (["--alpah", "0.2"], "No such option: --alpah"),
    (["--alpha"], "Option '--alpha' requires an argument"),
    (["--config", "{T}/nothing.yaml"], "--config {T}/nothing.yaml: no such file"),
    (["--config", "{T}/empty"], "--config {T}/empty: no such file"),
    (["--config", "{T}/list.yaml"], "--config {T}/list.yaml: expected a mapping"),
    (["--config", "{T}/bad.yaml"], "--config {T}/bad.yaml: cannot parse"),
    (["--config", "{T}/unknown.yaml"], "--config {T}/unknown.yaml: unknown key(s) not_a_key"),
    (["--config", "{T}/types.yaml"], "members must be int, got [1, 2]"),
    (["--set", "epochs=3"], "--set is retired: give --epochs 3 instead"),
    (["--set", "epochs"], "--set is retired: give each config key as its own flag"),
    (["--env-kwargs", "[1]"], "'[1]': expected KEY=VALUE or a JSON object"),
    (["--env-kwargs", "{1"], "--env-kwargs': not a JSON object"),
]


@pytest.mark.parametrize("args, message", BAD_RUNS, ids=[" ".join(a) for a, _ in BAD_RUNS])
def test_bad_run_input_is_one_clear_message_and_leaves_nothing(capsys, tmp_path, args, message):
    _files(tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    args = [a.replace("{T}", str(tmp_path)) for a in args]
    out = [] if "--out" in args else ["--out", str(tmp_path / "run")]
    code, _, err = invoke(capsys, "run", *TINY, *out, *args)
    assert code == 2
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    assert message.replace("{T}", str(tmp_path)) in lines[0]
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # nothing left
    assert (tmp_path / "afile").read_text() == "keep me"


BAD_COMMANDS = [
    (["sweep", "smoke", "--out", "{T}/afile"], "--out {T}/afile: exists and is not a directory"),
    (["sweep", "smoke", "--out", "{T}/sw", "--workers", "0"], "--workers must be >= 1, got 0"),
    (
        ["sweep", "smoke", "--out", "{T}/sw", "--backend", "bogus"],
        "Invalid value for '--backend': 'bogus' is not one of local, ray",
    ),
    (
        ["export", "{T}/empty", "--format", "csv", "--out", "{T}/x"],
        "Invalid value for '--format': 'csv' is not one of parquet, minari",
    ),
    (["sweep", "no-such-preset"], "neither a preset"),
    (["sweep", "{T}/bad.yaml", "--dry-run"], "sweep {T}/bad.yaml: cannot parse"),
    (["sweep", "{T}/list.yaml", "--dry-run"], "sweep {T}/list.yaml: expected a mapping"),
    (["report", "{T}/empty"], "holds no sweep.yaml"),
    (["report", "{T}/nothing"], "is not a directory"),
    (
        [
            "expert",
            "eval",
            "--env",
            "dadagger/PointMass-v0",
            "--expert",
            "point-mass",
            "--episodes",
            "0",
        ],
        "--episodes must be >= 1",
    ),
    (
        [
            "expert",
            "eval",
            "--env",
            "dadagger/PointMass-v0",
            "--expert",
            "point-mass",
            "--num-envs",
            "0",
        ],
        "num_envs must be >= 1, got 0",  # the check and message of `dadagger run`
    ),
    (
        [
            "expert",
            "eval",
            "--env",
            "dadagger/PointMass-v0",
            "--expert",
            "point-mass",
            "--env-kwargs",
            "[1]",
        ],
        "Invalid value for '--env-kwargs': '[1]': expected KEY=VALUE or a JSON object",
    ),
    (
        ["expert", "eval", "--expert-timeout", "0"],
        "expert_timeout must be > 0, got 0.0",
    ),
    (
        ["expert", "eval", "--method", "dagger"],
        "No such option: --method",
    ),
    (
        ["expert", "eval", "--env", "dadagger/PointMass-v0", "--expert", "sb3:{T}/m.zip"],
        "--expert sb3:{T}/m.zip",
    ),
    (["no-such-command"], "No such command 'no-such-command'"),
]


@pytest.mark.parametrize(
    "args, message", BAD_COMMANDS, ids=[" ".join(a[:2]) for a, _ in BAD_COMMANDS]
)
def test_bad_input_to_other_commands(capsys, tmp_path, args, message):
    _files(tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    code, _, err = invoke(capsys, *[a.replace("{T}", str(tmp_path)) for a in args])
    assert code == 2
    lines = err.splitlines()
    assert (
        len(lines) == 1
        and lines[0].startswith("error: ")
        and message.replace("{T}", str(tmp_path)) in lines[0]
    ), err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


EXPERTS = {
    "wrong_shape": "import numpy as np\ndef act(obs):\n    return np.zeros(3)\n",
    "nan": "import numpy as np\ndef act(obs):\n    return np.array([np.nan, 0.0])\n",
    "raises": "def act(obs):\n    raise RuntimeError('planner crashed')\n",
    "exits": "import os\ndef act(obs):\n    os._exit(3)\n",
    "not_numbers": "def act(obs):\n    return 'left'\n",
}
MESSAGES = {
    "wrong_shape": "shape",
    "nan": "NaN",
    "raises": "raised RuntimeError: planner crashed",
    "exits": "the expert's process died (exit code 3)",
    "not_numbers": "not numbers",
}


@pytest.mark.parametrize("kind", sorted(EXPERTS))
def test_bad_expert_answers_stop_and_leave_nothing(tmp_path, kind):
    path = tmp_path / f"{kind}.py"
    path.write_text(EXPERTS[kind])
    out = tmp_path / "run"
    done = cli(
        "run",
        *TINY[4:],
        "--env",
        "dadagger/PointMass-v0",
        "--expert",
        f"{path}:act",
        "--out",
        str(out),
    )
    assert done.returncode == 2, done.stderr
    assert MESSAGES[kind] in done.stderr and f"--expert {path}:act" in done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.splitlines()) == 1
    assert not out.exists()


ENV_MODULE = """
import gymnasium as gym, numpy as np
class E(gym.Env):
    observation_space = {obs}
    action_space = {act}
    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {{}}
gym.register('test/E-v0', entry_point=E)
def act(obs):
    return np.zeros(3)
"""


@pytest.mark.parametrize(
    "obs, act, message",
    [
        (
            "gym.spaces.Box(-1, 1, (2,))",
            "gym.spaces.MultiBinary(3)",
            "unsupported action space MultiBinary",
        ),
        (
            "gym.spaces.Dict({'a': gym.spaces.Box(-1, 1, (2,))})",
            "gym.spaces.Box(-1, 1, (3,))",
            "observation space",
        ),
    ],
)
def test_unsupported_spaces_are_refused(tmp_path, obs, act, message):
    path = tmp_path / "envmod.py"
    path.write_text(ENV_MODULE.format(obs=obs, act=act))
    out = tmp_path / "r"
    done = cli("run", *TINY[4:], "--env", "test/E-v0", "--expert", f"{path}:act", "--out", str(out))
    # the env is registered by importing the expert module, which the run does first
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr, (
        done.stderr
    )
    assert not out.exists()


def test_a_skip_not_on_the_allowed_list_is_found_and_an_allowed_one_is_not():
    from types import SimpleNamespace

    from tests.conftest import unexpected_skips

    def skipped(reason: str) -> SimpleNamespace:
        return SimpleNamespace(nodeid=reason, longrepr=("f.py", 1, f"Skipped: {reason}"))

    reports = [skipped("no CUDA device"), skipped("could not import 'pyarrow'")]
    assert unexpected_skips(reports) == [
        ("could not import 'pyarrow'", "could not import 'pyarrow'")
    ]
