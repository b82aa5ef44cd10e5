"""The config's groups: every key in exactly one, the flat order users see unchanged, each group
self-validating, and each layer handed its group and nothing else."""

from __future__ import annotations

import dataclasses
import inspect

import gymnasium as gym
import numpy as np
import pytest
from torch import nn

from dadagger.algorithm import evaluation, labelling, loop, rules, seeding
from dadagger.config import (
    GROUPS,
    KEYS,
    EvalConfig,
    ExpertConfig,
    FitConfig,
    NetConfig,
    RuleConfig,
    RunConfig,
    ScoringConfig,
)
from dadagger.errors import UserError
from dadagger.interfaces.flags import FIELDS
from dadagger.interfaces.remote.expert import RemoteExpert
from dadagger.learner import training
from dadagger.learner.model import Learner
from dadagger.learner.policies import EnsembleLinear
from tests.conftest import learner_of, tiny

# The order of the flat config before it was grouped: --help, config-keys, to_dict and sweep run
# names (whose tokens follow it) must keep it.
ORDER = [
    *("env", "env_kwargs", "expert", "method", "uncertainty", "members", "alpha", "threshold"),
    *("rule_kwargs", "disagreement", "iterations", "initial_episodes", "initial_steps"),
    *("initial_data", "budget", "rollout_episodes", "rollout_reset_options", "eval_episodes"),
    *("eval_every", "eval_seed", "test_episodes", "num_envs", "max_episode_steps", "act", "head"),
    *("bins", "output", "policy", "policy_kwargs", "hidden", "activation", "dropout"),
    *("cnn_channels", "normalize_obs", "fit", "epochs", "finetune_epochs", "patience"),
    *("precision", "fit_steps", "batch_size", "lr", "lr_schedule", "optimizer", "weight_decay"),
    *("class_weighting", "val_fraction", "diagnose_missed", "wrong_tolerance", "oneshot"),
    *("oneshot_labels", "log", "record_rollouts", "expert_timeout", "trust_pickle", "seed"),
    *("threads", "device"),
]


def _names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def test_the_groups_partition_the_keys_and_the_flat_order_is_unchanged():
    grouped = [name for group in GROUPS for name in _names(group)]
    assert sorted(grouped) == sorted(_names(RunConfig)) and len(set(grouped)) == len(grouped)
    assert list(KEYS) == ORDER == list(RunConfig().to_dict()) == list(FIELDS)
    assert repr(RunConfig()).startswith("RunConfig(env='dadagger/PointMass-v0', env_kwargs={}, ")
    for group in GROUPS:  # each key declared once, in its group, with its help and default
        for f in dataclasses.fields(group):
            assert f.metadata["help"] and FIELDS[f.name] is f


def test_a_part_is_its_group_with_the_configs_values():
    cfg = tiny(epochs=7, lr=0.5, dropout=0.3, method="kcenter", eval_seed=9)
    for group in GROUPS:
        part = cfg.part(group)
        assert type(part) is group
        assert dataclasses.asdict(part) == {k: getattr(cfg, k) for k in _names(group)}
    assert cfg.part(FitConfig).lr == 0.5 and cfg.part(EvalConfig).eval_seed == 9


@pytest.mark.parametrize(
    "group, changes, message",
    [
        (FitConfig, {"epochs": 0}, "epochs must be >= 1, got 0"),
        (FitConfig, {"lr": "fast"}, "lr must be a finite number, got 'fast'"),
        (NetConfig, {"dropout": 1.0}, r"dropout must be in \[0, 1\), got 1.0"),
        (EvalConfig, {"test_episodes": 3, "eval_seed": 2}, "test_episodes \\(3\\) uses the seeds"),
        (RuleConfig, {"method": "threshold"}, "method=threshold needs --threshold"),
        (ExpertConfig, {"expert_timeout": 0}, "expert_timeout must be > 0, got 0.0"),
        (ScoringConfig, {"members": 0}, "members must be >= 1, got 0"),
    ],
)
def test_each_group_checks_its_own_keys_in_the_configs_words(group, changes, message):
    with pytest.raises(UserError, match=f"^invalid config: {message}"):
        group(**changes)
    with pytest.raises(UserError, match=f"^invalid config: {message}"):
        RunConfig(**changes)
    group()  # its defaults are valid alone


def test_keys_of_two_groups_are_checked_by_the_run_config():
    with pytest.raises(UserError, match="members \\(M\\) must be >= 2"):
        RunConfig(members=1)
    ScoringConfig(members=1)  # alone, M=1 is one member: only a scoring rule needs two
    with pytest.raises(UserError, match="dropout scoring needs dropout > 0"):
        RunConfig(dropout=0.0)
    NetConfig(dropout=0.0)
    with pytest.raises(UserError, match=r"diagnose_missed .* not remote"):
        RunConfig(diagnose_missed=True, expert="remote")


def test_each_layer_is_typed_to_take_its_group():
    def hint(fn, name: str = "cfg") -> str:  # as written (rules names its group for mypy only)
        return inspect.signature(fn).parameters[name].annotation

    assert (hint(Learner.__init__), hint(Learner.__init__, "scoring_cfg")) == (
        "NetConfig",
        "ScoringConfig",
    )
    assert hint(training.fit) == "FitConfig" and hint(rules.from_config) == "RuleConfig"
    assert hint(labelling.start) == hint(labelling.Labeller.open) == "ExpertConfig"
    for fn in (seeding.rollout_seeds, seeding.eval_seeds, seeding.held_out_seeds, evaluation.stale):
        assert hint(fn) == "EvalConfig"
    assert hint(RemoteExpert.open, "run") == "dict[str, Any]"  # the run's mapping, to bind to
    # only the loop (which hands out the parts), the run directory and the experiments see it all
    assert hint(loop.Loop.__init__) == "RunConfig"


def test_a_run_hands_each_layer_exactly_its_group(monkeypatch, tmp_path):
    handed: dict[str, set[type]] = {}

    def spy(name: str, fn):
        def wrapped(*args, **kwargs):
            cfg = kwargs.get("cfg", next((a for a in args if dataclasses.is_dataclass(a)), None))
            handed.setdefault(name, set()).add(type(cfg))
            return fn(*args, **kwargs)

        return wrapped

    class SpyLearner(Learner):
        def __init__(self, cfg, scoring_cfg, *args) -> None:
            handed.setdefault("learner", set()).add(type(cfg))
            handed.setdefault("learner scoring", set()).add(type(scoring_cfg))
            super().__init__(cfg, scoring_cfg, *args)

    monkeypatch.setattr(loop, "Learner", SpyLearner)
    monkeypatch.setattr(loop, "fit", spy("fit", loop.fit))
    monkeypatch.setattr(training, "fit", spy("oneshot fit", training.fit))
    monkeypatch.setattr(loop, "rollout_seeds", spy("rollout_seeds", loop.rollout_seeds))
    monkeypatch.setattr(loop, "eval_seeds", spy("eval_seeds", loop.eval_seeds))
    monkeypatch.setattr(evaluation, "held_out_seeds", spy("test seeds", evaluation.held_out_seeds))
    monkeypatch.setattr(labelling, "start", spy("expert", labelling.start))
    monkeypatch.setattr(rules, "from_config", spy("rule", rules.from_config))
    loop.run(tiny(iterations=1, test_episodes=1, oneshot=True), tmp_path, progress=False)
    assert handed == {
        "learner": {NetConfig},
        "learner scoring": {ScoringConfig},
        "fit": {FitConfig},
        "oneshot fit": {FitConfig},
        "rollout_seeds": {EvalConfig},
        "eval_seeds": {EvalConfig},
        "test seeds": {EvalConfig},
        "expert": {ExpertConfig},
        "rule": {RuleConfig},
    }


def test_the_default_recipe_is_resolved_by_the_network():
    """``auto`` (results/learner/): a 256-256-256 ReLU MLP fitted for 20,000 cosine-annealed
    steps for vectors; the CNN keeps its unstudied recipe (a 256-128 head, 30 epochs at a
    constant rate); a key the user gives wins."""
    fit, net = RunConfig().part(FitConfig), RunConfig().part(NetConfig)
    assert (fit.epochs, fit.lr_schedule, net.hidden) == ("auto", "auto", "auto")
    assert net.activation == "relu"
    assert [fit.epochs_of(b, image=False) for b in (15, 313)] == [1334, 64]  # ceil(20000 / b)
    assert fit.epochs_of(15, image=True) == 30
    assert (fit.schedule(image=False), fit.schedule(image=True)) == ("cosine", "constant")
    assert (net.widths(image=False), net.widths(image=True)) == ([256, 256, 256], [256, 128])
    assert RunConfig(epochs=3).part(FitConfig).epochs_of(15, image=False) == 3
    assert RunConfig(epochs=3, fit_steps=100).part(FitConfig).epochs_of(15, image=False) == 7
    assert RunConfig(lr_schedule="constant").part(FitConfig).schedule(image=False) == "constant"
    assert RunConfig(hidden=[8]).part(NetConfig).widths(image=True) == [8]

    act = gym.spaces.Box(-1, 1, (2,), np.float32)
    vector = Learner(net, RunConfig().part(ScoringConfig), gym.spaces.Box(-1, 1, (5,)), act)
    linears = [m.weight.shape[-1] for m in vector.net.modules() if isinstance(m, EnsembleLinear)]
    assert linears == [256, 256, 256, 2]
    assert any(isinstance(m, nn.ReLU) for m in vector.net.modules())
    image = gym.spaces.Box(0, 255, (48, 48, 3), np.uint8)
    car = Learner(net, RunConfig().part(ScoringConfig), image, act)
    linears = [m.weight.shape[-1] for m in car.net.modules() if isinstance(m, EnsembleLinear)]
    assert linears == [256, 128, 2]


def test_a_fit_resolves_its_recipe_for_its_network(monkeypatch):
    seen = []
    real = FitConfig.epochs_of

    def spy(self, batches, image):
        seen.append(image)
        return real(self, batches, image)

    monkeypatch.setattr(FitConfig, "epochs_of", spy)
    cfg = tiny()
    learner = learner_of(cfg, gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, (1,)))
    obs = np.random.default_rng(0).normal(size=(40, 3)).astype(np.float32)
    training.fit(learner, obs, obs[:, :1], cfg.part(FitConfig), np.random.default_rng(0))
    assert seen == [False]
