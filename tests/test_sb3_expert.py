"""Tests for the SB3 zip expert: deterministic batched labels, algorithm detection, errors."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from dadagger.errors import UserError
from dadagger.experts.sb3_expert import load_sb3

sb3 = pytest.importorskip("stable_baselines3")

ENVS = {"DQN": "CartPole-v1"}  # the others act in Pendulum's Box


def save_untrained(algo: str, tmp_path, **kwargs):
    cls = getattr(sb3, algo)
    env_id = ENVS.get(algo, "Pendulum-v1")
    policy_kwargs = {"net_arch": [8]}
    model = cls("MlpPolicy", env_id, policy_kwargs=policy_kwargs, device="cpu", seed=0, **kwargs)
    path = tmp_path / f"{algo.lower()}_model.zip"
    model.save(path)
    return model, path


def sample_obs(model, n: int = 16) -> np.ndarray:
    model.observation_space.seed(0)
    return np.stack([model.observation_space.sample() for _ in range(n)])


@pytest.mark.parametrize("algo", ["SAC", "TD3", "DDPG", "PPO", "A2C", "DQN"])
def test_labels_equal_deterministic_predict(tmp_path, algo):
    model, path = save_untrained(algo, tmp_path)
    expert = load_sb3(path)
    obs = sample_obs(model)
    expected, _ = model.predict(obs, deterministic=True)
    actions = expert(obs)
    assert expert.algo == algo and expert.uses_privileged is False
    assert actions.shape == (len(obs), *model.action_space.shape)
    np.testing.assert_allclose(actions, expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(expert(obs), actions)  # deterministic: same labels again


def test_spec_form_and_bare_name(tmp_path):
    model, path = save_untrained("SAC", tmp_path)
    obs = sample_obs(model, n=4)
    by_spec = load_sb3(f"sac:{path}")
    by_bare_name = load_sb3(path.with_suffix(""))  # SB3 appends .zip too
    assert by_spec.algo == by_bare_name.algo == "SAC"
    np.testing.assert_array_equal(by_spec(obs), by_bare_name(obs))
    assert by_spec(obs[:0]).shape == (0, 1)


def test_wrong_algorithm_in_spec(tmp_path):
    _, path = save_untrained("SAC", tmp_path)
    with pytest.raises(UserError, match="DQN cannot load it"):
        load_sb3(f"DQN:{path}")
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


def _hide_policy_module(path) -> None:
    """Rewrite the zip as if its policy class came from a user's own module."""
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(members["data"])
    data["policy_class"]["__module__"] = "my_project.policies"
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as archive:
        for name, content in members.items():
            archive.writestr(name, content)


@pytest.mark.parametrize("algo", ["TD3", "PPO"])
def test_unknown_policy_module_tries_each_algorithm(tmp_path, algo):
    model, path = save_untrained(algo, tmp_path)
    _hide_policy_module(path)
    expert = load_sb3(path)
    obs = sample_obs(model, n=4)
    assert expert.algo == algo  # first that loads: A2C would read as PPO, DDPG as TD3 (same labels)
    np.testing.assert_allclose(expert(obs), model.predict(obs, deterministic=True)[0], atol=1e-6)
