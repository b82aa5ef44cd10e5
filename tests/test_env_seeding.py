"""A run is a function of its config and seed only where the env's reset(seed) reproduces: the
check the loop makes at a run's start, and episode success read from either key envs use."""

import gymnasium as gym
import numpy as np
import pytest

from dadagger import run
from dadagger.algorithm.rollout import episode_success
from dadagger.envs import reset_reproduces
from tests.conftest import tiny


class Drifting(gym.Env):
    """Starts where an rng that no reset seeds says: like Meta-World's MT1 task pick."""

    observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (2,), np.float32)

    def __init__(self) -> None:
        self.rng = np.random.default_rng()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.rng.uniform(-1, 1, 2).astype(np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), 0.0, True, False, {}


gym.register("test/Drifting-v0", entry_point=Drifting, max_episode_steps=5)


def test_a_reproducible_env_passes_and_an_unseeded_start_fails():
    assert reset_reproduces("dadagger/PointMass-v0", 7)
    assert reset_reproduces("dadagger/CarRacing-v0", 7, obs_size=16)
    assert not reset_reproduces("test/Drifting-v0", 7)


def test_a_run_on_an_env_that_does_not_reproduce_warns_naming_it(tmp_path, recwarn):
    run(tiny(), tmp_path / "ok", progress=False)
    assert not [w for w in recwarn if "does not reproduce" in str(w.message)]
    with pytest.warns(UserWarning, match="--env test/Drifting-v0: reset.* does not reproduce"):
        run(tiny(env="test/Drifting-v0"), tmp_path / "drift", progress=False)


@pytest.mark.parametrize(
    "info, success",
    [
        ({"is_success": True}, True),
        ({"success": 1.0}, True),  # Meta-World's key
        ({"success": 0.0}, False),
        ({"is_success": False, "success": 1.0}, False),  # Gymnasium's key first
        ({}, None),
    ],
)
def test_episode_success_reads_either_key(info, success):
    assert episode_success(info) is success
