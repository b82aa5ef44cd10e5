"""Tests for the SB3 zip expert: the pickle-free loader equals SB3's predict, refuses what it
cannot rebuild and never runs a crafted zip's code; SB3's own loader behind trust_pickle."""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import pickle
import shlex
import zipfile

import numpy as np
import pytest
import stable_baselines3 as sb3
import torch

from dadagger.errors import UserError
from dadagger.experts.sb3_expert import SB3Expert, SB3Policy, load_sb3

ENVS = {"DQN": "CartPole-v1"}  # the others act in Pendulum's Box
TRAINING = {  # a few hundred steps: the weights move away from their initialisation
    "SAC": {"learning_starts": 100, "batch_size": 32},
    "TD3": {"learning_starts": 100, "batch_size": 32},
    "PPO": {"n_steps": 64, "batch_size": 32, "n_epochs": 2},
}


def save_model(
    algo: str, tmp_path, *, env_id: str | None = None, steps: int = 0, policy_kwargs=None, **kwargs
):
    cls = getattr(sb3, algo)
    model = cls(
        "MlpPolicy",
        env_id or ENVS.get(algo, "Pendulum-v1"),
        policy_kwargs=policy_kwargs or {"net_arch": [8]},
        device="cpu",
        seed=0,
        **(TRAINING.get(algo, {}) if steps else {}),
        **kwargs,
    )
    if steps:
        model.learn(steps)
    path = tmp_path / f"{algo.lower()}_model.zip"
    model.save(path)
    return model, path


def sample_obs(model, n: int = 32) -> np.ndarray:
    model.observation_space.seed(0)
    return np.stack([model.observation_space.sample() for _ in range(n)])


@pytest.mark.parametrize(
    "algo, steps", [("SAC", 300), ("TD3", 300), ("PPO", 128), ("DDPG", 0), ("A2C", 0), ("DQN", 0)]
)
def test_labels_equal_deterministic_predict_without_unpickling(tmp_path, algo, steps):
    model, path = save_model(algo, tmp_path, steps=steps)
    expert = load_sb3(path)
    obs = sample_obs(model)
    expected, _ = model.predict(obs, deterministic=True)
    actions = expert(obs)
    assert isinstance(expert, SB3Policy) and expert.algo == algo and expert.uses_privileged is False
    assert (
        actions.shape == (len(obs), *model.action_space.shape) and actions.dtype == expected.dtype
    )
    np.testing.assert_array_equal(actions, expected)
    np.testing.assert_array_equal(expert(obs), actions)  # deterministic: same labels again


@pytest.mark.parametrize(
    "algo, env_id, policy_kwargs",
    [
        (
            "SAC",
            "Pendulum-v1",
            {"net_arch": {"pi": [8, 4], "qf": [5]}, "activation_fn": torch.nn.Tanh},
        ),
        (
            "PPO",
            "Pendulum-v1",
            {
                "net_arch": {"pi": [8], "vf": [4]},
                "activation_fn": torch.nn.ReLU,
                "ortho_init": False,
            },
        ),
        ("PPO", "CartPole-v1", {"net_arch": [6, 6]}),  # Discrete actions: the argmax of the logits
        ("PPO", "MountainCarContinuous-v0", {"net_arch": []}),  # no hidden layer
    ],
)
def test_other_architectures_and_activations(tmp_path, algo, env_id, policy_kwargs):
    model, path = save_model(algo, tmp_path, env_id=env_id, policy_kwargs=policy_kwargs)
    with torch.no_grad():  # larger weights: tanh saturates and PPO's actions are clipped
        for p in model.policy.parameters():
            p.mul_(3.0)
    model.save(path)
    obs = sample_obs(model)
    np.testing.assert_array_equal(load_sb3(path)(obs), model.predict(obs, deterministic=True)[0])


def test_trust_pickle_uses_sb3s_own_loader(tmp_path):
    model, path = save_model("SAC", tmp_path)
    trusted = load_sb3(path, trust_pickle=True)
    obs = sample_obs(model, n=4)
    assert isinstance(trusted, SB3Expert) and trusted.algo == "SAC"
    np.testing.assert_array_equal(trusted(obs), load_sb3(path)(obs))


def test_spec_form_and_bare_name(tmp_path):
    model, path = save_model("SAC", tmp_path)
    obs = sample_obs(model, n=4)
    by_spec = load_sb3(f"sac:{path}")
    by_bare_name = load_sb3(path.with_suffix(""))  # SB3 appends .zip too
    assert by_spec.algo == by_bare_name.algo == "SAC"
    np.testing.assert_array_equal(by_spec(obs), by_bare_name(obs))
    assert by_spec(obs[:0]).shape == (0, 1)


def test_wrong_algorithm_in_spec(tmp_path):
    _, path = save_model("SAC", tmp_path)
    with pytest.raises(UserError, match="DQN cannot load it"):
        load_sb3(f"DQN:{path}")
    with pytest.raises(UserError, match="DQN cannot load it"):
        load_sb3(f"DQN:{path}", trust_pickle=True)
    with pytest.raises(UserError, match="unknown SB3 algorithm 'TRPO'"):
        load_sb3(path, algo="TRPO")


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match=r"nope\.zip: no such Stable-Baselines3 model file"):
        load_sb3(tmp_path / "nope.zip")


def test_not_an_sb3_zip(tmp_path):
    garbage = tmp_path / "garbage.zip"
    garbage.write_bytes(b"not a zip")
    with pytest.raises(UserError, match=r"garbage\.zip: not a Stable-Baselines3 model zip"):
        load_sb3(garbage)
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as archive:
        archive.writestr("readme.txt", "hello")
    with pytest.raises(UserError, match=r"other\.zip: not a Stable-Baselines3 model zip"):
        load_sb3(other)


def _rewrite(path, change_data=None, members=None) -> None:
    """Rewrite the zip with its ``data`` JSON changed, or some members replaced."""
    with zipfile.ZipFile(path) as archive:
        content = {name: archive.read(name) for name in archive.namelist()}
    if change_data:
        data = json.loads(content["data"])
        change_data(data)
        content["data"] = json.dumps(data).encode()
    content |= members or {}
    with zipfile.ZipFile(path, "w") as archive:
        for name, blob in content.items():
            archive.writestr(name, blob)


@pytest.mark.parametrize("algo", ["TD3", "PPO"])
def test_custom_policy_class_refused_unless_trusted(tmp_path, algo):
    model, path = save_model(algo, tmp_path)
    _rewrite(path, lambda d: d["policy_class"].__setitem__("__module__", "my_project.policies"))
    with pytest.raises(
        UserError,
        match=r"my_project\.policies.* not one of SB3's standard MLP policies.*--trust-pickle",
    ):
        load_sb3(path)
    expert = load_sb3(path, trust_pickle=True)  # SB3 itself: tries each algorithm
    obs = sample_obs(model, n=4)
    assert expert.algo == algo  # first that loads: A2C would read as PPO, DDPG as TD3 (same labels)
    np.testing.assert_allclose(expert(obs), model.predict(obs, deterministic=True)[0], atol=1e-6)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d["policy_kwargs"].__setitem__("use_sde", True), "gSDE"),
        (lambda d: d["policy_kwargs"].__setitem__("dueling", True), "policy_kwargs dueling"),
        (
            lambda d: d["policy_kwargs"].__setitem__("activation_fn", "<class 'my.Swish'>"),
            "activation_fn",
        ),
        (
            lambda d: d["action_space"].__setitem__(
                ":type:", "<class 'gymnasium.spaces.multi_binary.MultiBinary'>"
            ),
            "MultiBinary",
        ),
        (lambda d: d["action_space"].__setitem__("low", "[-2. -2. ... -2.]"), "values left out"),
        (
            lambda d: d["observation_space"].update(_shape=[5], low_repr="-1.0", high_repr="1.0"),
            "input layer does not take",
        ),
    ],
)
def test_what_cannot_be_rebuilt_is_refused_with_a_message(tmp_path, change, message):
    _, path = save_model("SAC", tmp_path)
    _rewrite(path, change)
    with pytest.raises(UserError, match=message):
        load_sb3(path)


class _Exploit:
    def __init__(self, fn, arg):
        self.fn, self.arg = fn, arg

    def __reduce__(self):
        return self.fn, (self.arg,)


def _payload(marker) -> bytes:
    return pickle.dumps(_Exploit(os.system, f"touch {shlex.quote(str(marker))}"))


def test_crafted_data_is_never_unpickled(tmp_path):
    model, path = save_model("SAC", tmp_path)
    marker = tmp_path / "pwned"
    evil = base64.b64encode(_payload(marker)).decode()

    def plant(data):
        for key in ("observation_space", "action_space", "lr_schedule", "policy_kwargs"):
            if isinstance(data.get(key), dict):
                data[key][":serialized:"] = evil

    _rewrite(path, plant)
    obs = sample_obs(model, n=4)
    np.testing.assert_array_equal(load_sb3(path)(obs), model.predict(obs, deterministic=True)[0])
    assert not marker.exists()
    with contextlib.suppress(UserError):  # the control: SB3's loader runs the payload
        load_sb3(path, trust_pickle=True)
    assert marker.exists()


def test_crafted_weights_are_refused_without_running_them(tmp_path):
    _, path = save_model("SAC", tmp_path)
    marker = tmp_path / "pwned"
    buf = io.BytesIO()
    torch.save({"actor.mu.weight": _Exploit(os.system, f"touch {shlex.quote(str(marker))}")}, buf)
    _rewrite(path, members={"policy.pth": buf.getvalue()})
    with pytest.raises(UserError, match=r"policy\.pth is not plain tensors.*--trust-pickle"):
        load_sb3(path)
    assert not marker.exists()
    torch.load(io.BytesIO(buf.getvalue()), weights_only=False)  # the control: a plain load runs it
    assert marker.exists()
