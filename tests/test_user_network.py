"""A user's network (``--policy``): a ResNet with BatchNorm (examples/resnet_policy.py) runs the
loop on image envs with dropout scoring, ensembles, bootstrap and fine-tuning; its checkpoints
restore, and a killed run resumes bitwise; the checks around the factory are one line each."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from dadagger import RunConfig, run
from dadagger.errors import UserError
from dadagger.learner.policies import ModulePolicy
from dadagger.storage.data import DatasetStore
from dadagger.storage.rundir import RunDir
from tests.conftest import learner_of, tiny

RESNET = f"{Path(__file__).parent.parent / 'examples' / 'resnet_policy.py'}:resnet"
PIXELS = gym.spaces.Box(0, 255, shape=(16, 16, 3), dtype=np.uint8)
ACTION = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


def _pixels(**changes) -> RunConfig:
    base = {
        "env": "dadagger/PixelPoint-v0",
        "expert": "pixel-point",
        "policy": RESNET,
        "policy_kwargs": {"width": 4},
        "members": 3,
    }
    return tiny(**(base | changes))


def _outcome(path: Path, metrics: list[dict]) -> tuple:
    """Everything a run leaves but timings: metrics, the dataset's columns, the weights."""
    rows = [{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in metrics]
    store = DatasetStore(path / "dataset")
    columns = {name: store[name].tobytes() for name in store.columns}
    state = json.loads((path / "state.json").read_text())
    return rows, columns, [c["sha256"] for c in state["checkpoints"]]


@pytest.mark.parametrize(
    "changes",
    [
        {"uncertainty": "dropout"},
        {
            "uncertainty": "bootstrap",
            "fit": "finetune",
            "finetune_epochs": 1,
            "method": "kcenter",  # in the net's embed space
            "act": "sample",
        },
    ],
    ids=["dropout", "bootstrap-finetune-kcenter"],
)
def test_a_user_resnet_runs_the_loop_and_its_checkpoint_restores(tmp_path, changes):
    cfg = _pixels(**changes)
    result = run(cfg, tmp_path, progress=False)
    assert [row["queries"] for row in result.metrics[1:]] == [8, 8]  # ceil(0.2 x 40 visited)
    assert all(np.isfinite(row["train_loss"]) for row in result.metrics)
    state = json.loads((tmp_path / "state.json").read_text())
    weights = RunDir(tmp_path).load_checkpoint(state["checkpoints"][-1])
    members = 1 if cfg.uncertainty == "dropout" else cfg.members
    stats = [weights[f"nets.{k}.body.1.running_mean"] for k in range(members)]
    assert f"nets.{members}.body.1.running_mean" not in weights
    assert all(s.abs().sum() > 0 for s in stats)  # the fit's batch statistics are saved
    if members > 1:  # each member is its own factory call, its own init
        assert not torch.equal(weights["nets.0.head.1.weight"], weights["nets.1.head.1.weight"])
    restored = learner_of(cfg, PIXELS, ACTION)
    restored.net.load_state_dict(weights)
    obs = DatasetStore(tmp_path / "dataset")["obs"]
    before = {k: v.clone() for k, v in restored.net.state_dict().items()}
    torch.manual_seed(0)
    actions, scores = restored.act(obs), restored.scores(obs)
    torch.manual_seed(0)
    assert np.array_equal(actions, restored.act(obs))
    assert np.array_equal(scores, restored.scores(obs)) and scores.max() > 0
    restored.features(obs)
    after = restored.net.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # no BatchNorm stat moved


def test_a_car_racing_run_extended_by_resume_equals_the_run_straight(tmp_path):
    """CarRacing at 48x48, an ensemble of two: 1 iteration, and 0 then resumed to 1, are
    bitwise one run (the resumed one starts from iteration 0's checkpoint: weights and BatchNorm
    statistics)."""
    cfg = tiny(
        env="dadagger/CarRacing-v0",
        env_kwargs={"obs_size": 48, "action_repeat": 3},
        expert="car-racing-pid",
        max_episode_steps=10,
        eval_episodes=1,
        policy=RESNET,
        policy_kwargs={"width": 4},
        uncertainty="ensemble",
        members=2,
        iterations=1,
        fit="finetune",
        finetune_epochs=1,
        act="sample",
    )
    straight = run(cfg, tmp_path / "straight", progress=False)
    run(cfg.replace(iterations=0), tmp_path / "extended", progress=False)
    extended = run(cfg, tmp_path / "extended", resume=True, progress=False)
    assert _outcome(tmp_path / "straight", straight.metrics) == _outcome(
        tmp_path / "extended", extended.metrics
    )


RUN = """import json, sys
from dadagger import RunConfig, run
run(RunConfig.from_dict(json.loads(sys.argv[1])), sys.argv[2], progress=False)
"""


def test_a_run_killed_in_a_fit_resumes_bitwise(tmp_path):
    """SIGKILL during iteration 1's fit (dropout scoring, fine-tuning), then resume from
    iteration 0's checkpoint: the run of one that was never stopped, weights included."""
    cfg = _pixels(fit="finetune", finetune_epochs=1, act="sample")
    straight = run(cfg, tmp_path / "straight", progress=False)
    env = os.environ | {"DADAGGER_CRASH_AT": "fit:2"}
    args = [sys.executable, "-c", RUN, json.dumps(cfg.to_dict()), str(tmp_path / "run")]
    killed = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert json.loads((tmp_path / "run" / "state.json").read_text())["completed"] == 0
    resumed = run(cfg, tmp_path / "run", resume=True, progress=False)
    assert _outcome(tmp_path / "straight", straight.metrics) == _outcome(
        tmp_path / "run", resumed.metrics
    )


# --- the adapter and the factory's checks ------------------------------------------------------


class Tiny(nn.Module):
    def __init__(self, out_dim: int, dropout: float = 0.5) -> None:
        super().__init__()
        self.bn = nn.BatchNorm1d(2)
        self.drop = nn.Dropout(dropout)
        self.out = nn.Linear(2, out_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.drop(self.bn(x)))


def test_dropout_samples_use_only_the_dropout_modules_and_ensembles_stack_members():
    torch.manual_seed(0)
    policy = ModulePolicy([Tiny(3)], obs_shape=(2,), image=False, out_dim=3)
    obs = torch.randn(600, 2)  # more than a pass's rows: passed in parts
    policy.train()
    policy(obs)  # a training pass moves the BatchNorm statistics
    stats = policy.nets[0].bn.running_mean.clone()
    policy.set_dropout(True)
    assert policy.nets[0].drop.training and not policy.nets[0].bn.training
    samples = policy.sample(obs, 4)
    assert samples.shape == (4, 600, 3) and not torch.equal(samples[0], samples[1])
    assert torch.equal(policy.nets[0].bn.running_mean, stats)
    policy.set_dropout(False)
    assert not any(m.training for m in policy.modules())
    assert torch.equal(policy(obs)[0], policy(obs)[0])  # dropout off: deterministic
    ensemble = ModulePolicy([Tiny(3), Tiny(3)], obs_shape=(2,), image=False, out_dim=3).eval()
    out = ensemble(obs)
    assert out.shape == (2, 600, 3) and not torch.equal(out[0], out[1])
    assert torch.equal(ensemble.embed(obs), obs)  # no embed method: the preprocessed input


def _factory(tmp_path, body: str) -> str:
    (tmp_path / "net.py").write_text(
        "import torch\nfrom torch import nn\n" + body + "\n" + TINY_SOURCE
    )
    return f"{tmp_path / 'net.py'}:make"


TINY_SOURCE = """
class Tiny(nn.Module):
    def __init__(self, out_dim, dropout=0.5):
        super().__init__()
        self.bn, self.drop, self.out = nn.BatchNorm1d(2), nn.Dropout(dropout), nn.Linear(2, out_dim)

    def forward(self, x):
        return self.out(self.drop(self.bn(x)))
"""
VECTOR = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


@pytest.mark.parametrize(
    "body, changes, message",
    [
        ("def make(obs_space, out_dim):\n    return Tiny(out_dim)", {}, "cannot be called as"),
        (
            "def make(obs_space, action_space, out_dim, cfg):\n    return Tiny(out_dim)",
            {"policy_kwargs": {"width": 3}},
            r"out_dim, cfg, \*\*policy_kwargs\): got an unexpected keyword argument 'width'",
        ),
        ("def make(*args):\n    return 'a net'", {}, "returned a str, not a torch.nn.Module"),
        ("make = 3", {}, r"not callable \(int\); it must be a factory"),
    ],
    ids=["signature", "kwargs", "not-a-module", "not-callable"],
)
def test_a_bad_factory_is_one_line_naming_the_option(tmp_path, body, changes, message):
    cfg = tiny(policy=_factory(tmp_path, body), **changes)
    with pytest.raises(UserError, match=f"^--policy '.*net.py:make': .*{message}"):
        learner_of(cfg, VECTOR, ACTION)


def test_dropout_is_needed_only_to_score_by_dropout(tmp_path):
    """The loop, which knows both the rule and the network, refuses a network without dropout
    for a rule that scores dropout samples, before any label is bought."""
    spec = _factory(tmp_path, "def make(o, a, out_dim, cfg):\n    return Tiny(out_dim, 0.0)")
    for changes in ({"method": "dagger"}, {"uncertainty": "ensemble"}):  # no dropout samples
        run(tiny(policy=spec, iterations=0, **changes), tmp_path / str(changes), progress=False)
    # dropout=0 is the built-in nets' rate: the config leaves a user's network to the loop
    for changes in ({}, {"dropout": 0.0}):
        with pytest.raises(
            UserError,
            match=r"^--policy '.*net.py:make': the network has no nn\.Dropout module with p > 0, "
            r"so its dropout samples cannot disagree; add one, or use --uncertainty ensemble$",
        ):
            run(tiny(policy=spec, **changes), tmp_path / "refused", progress=False)
        assert not (tmp_path / "refused").exists()


def test_a_wrong_output_shape_and_config_mistakes_are_user_errors(tmp_path):
    spec = _factory(tmp_path, "def make(o, a, out_dim, cfg):\n    return Tiny(out_dim + 1)")
    learner = learner_of(tiny(policy=spec), VECTOR, ACTION)
    with pytest.raises(
        UserError,
        match=r"returned \(4, 2\) for a batch of 4; it must return \(B, out_dim\) = \(4, 1\)",
    ):
        learner.act(np.zeros((4, 2), np.float32))
    with pytest.raises(UserError, match=r"policy must be package\.module:attr"):
        tiny(policy="resnet")
    with pytest.raises(UserError, match="policy_kwargs are the arguments of a policy factory"):
        tiny(policy_kwargs={"width": 3})
