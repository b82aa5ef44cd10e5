"""dadagger/Corridor-v0, the demo's task: a valid Gymnasium env whose expert always reaches the
end, and whose corners must be taken early (so a learner's mistakes there end the episode)."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from dadagger.envs import make_env
from dadagger.envs.toy import Corridor, corridor_expert
from dadagger.experts import load_expert

SEEDS = range(20)


def play(policy, seed: int) -> tuple[float, bool, int]:
    """(return, success, steps) of one episode of the registered env (its time limit included)."""
    env = make_env("dadagger/Corridor-v0")
    obs, _ = env.reset(seed=seed)
    total, steps, done, info = 0.0, 0, False, {}
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        assert env.observation_space.contains(obs)
        total, steps, done = total + reward, steps + 1, terminated or truncated
    return total, bool(info["is_success"]), steps


def test_passes_check_env():
    check_env(Corridor(), skip_render_check=True)
    check_env(make_env("dadagger/Corridor-v0").unwrapped, skip_render_check=True)


def test_the_builtin_expert_reaches_the_end_of_every_corridor():
    expert = load_expert("corridor")
    results = [play(lambda obs: expert(obs[None])[0], seed) for seed in SEEDS]
    assert all(success for _, success, _ in results), results
    # the return is the share of the corridor covered, 100 at its end (the demo's EXPERT_RETURN)
    assert np.allclose([ret for ret, _, _ in results], 100.0)
    assert max(steps for _, _, steps in results) < 400 * 0.8  # well inside the time limit


def test_turning_only_past_the_corner_or_not_at_all_ends_in_the_wall():
    """The corners are what a learner must be taught: without the corner ahead in its input, the
    expert's own rule fails most corridors, and doing nothing (the walls' pull alone) fails all."""

    def blind(obs: np.ndarray) -> np.ndarray:  # the next corner always out of sight
        return corridor_expert(np.array([obs[0], obs[1], 1.0, obs[3]], dtype=np.float32))

    blind_successes = [play(blind, seed)[1] for seed in SEEDS]
    assert sum(blind_successes) <= len(SEEDS) // 2, blind_successes
    assert not any(play(lambda obs: np.zeros(1, np.float32), seed)[1] for seed in SEEDS)


def test_same_seed_same_corridor_and_step_after_the_end_refused():
    def trajectory(seed: int) -> np.ndarray:
        env = Corridor()
        obs = [env.reset(seed=seed)[0]]
        obs += [env.step(np.array([0.1], np.float32))[0] for _ in range(25)]  # the first straight
        return np.array(obs)

    np.testing.assert_array_equal(trajectory(3), trajectory(3))
    assert not np.array_equal(trajectory(3), trajectory(4))  # a new corridor each seed
    env = Corridor()
    env.reset(seed=0)
    done = False
    while not done:  # full turn: into the wall
        done = env.step(np.array([1.0], np.float32))[2]
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step(np.array([0.0], np.float32))
