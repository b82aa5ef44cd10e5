"""The Car Racing wrappers one at a time: each passes Gymnasium's ``check_env`` over the physics
env, and each makes its one change (checked on small stub envs where the physics is not needed)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from dadagger.envs import make_env
from dadagger.envs.car_racing import CarRacingPhysics
from dadagger.envs.car_racing.wrappers import (
    ActionRepeat,
    Downsample,
    HoldSpeed,
    OffTrackTermination,
    RenderObservation,
    StateImage,
    StepLimit,
)


def steered() -> gym.Env:
    return HoldSpeed(CarRacingPhysics(), target_speed=30.0)


CHAINS = {
    "CarRacingPhysics": CarRacingPhysics,
    "HoldSpeed": steered,
    "OffTrackTermination": lambda: OffTrackTermination(steered(), max_cross_track=10.0),
    "StepLimit": lambda: StepLimit(steered(), max_steps=50),
    "ActionRepeat": lambda: ActionRepeat(steered(), repeat=3),
    "StateImage": lambda: StateImage(steered()),
    "Downsample": lambda: Downsample(StateImage(steered()), factor=2),
    "RenderObservation": lambda: RenderObservation(StateImage(steered()), "rgb_array"),
}


@pytest.mark.parametrize("name", list(CHAINS))
def test_each_wrapper_passes_check_env(name):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version.*")
        warnings.filterwarnings("ignore", message=".*not having a spec.*")  # built without make
        # the record (the physics env's observation) has no natural bounds
        warnings.filterwarnings("ignore", message=".*Box observation space m.*infinity.*")
        check_env(CHAINS[name]())


def test_registered_env_passes_check_env():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version.*")
        check_env(make_env("dadagger/CarRacing-v0", action_repeat=3, obs_size=48))


class Stub(gym.Env):
    """Reward = step number; ends (terminated) after ``length`` steps; obs = a counting image."""

    def __init__(self, length: int = 5) -> None:
        self.length = length
        self.observation_space = spaces.Box(0, 255, (4, 6, 3), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        return self._obs(), float(self.t), self.t >= self.length, False, {"t": self.t}

    def _obs(self) -> np.ndarray:
        return (np.arange(72, dtype=np.uint8).reshape(4, 6, 3) + self.t).astype(np.uint8)


def test_action_repeat_sums_rewards_and_stops_at_the_end():
    env = ActionRepeat(Stub(length=5), repeat=3)
    env.reset(seed=0)
    obs, reward, terminated, _, info = env.step(np.zeros(1))
    assert (reward, terminated, info["t"]) == (6.0, False, 3)
    obs, reward, terminated, _, info = env.step(np.zeros(1))
    assert (reward, terminated, info["t"]) == (9.0, True, 5)  # 4 + 5: stopped at the end
    assert np.array_equal(obs, Stub(length=5).reset()[0] + 5)


def test_step_limit_truncates_only_where_nothing_else_ended():
    env = StepLimit(Stub(length=100), max_steps=3)
    env.reset(seed=0)
    ends = [env.step(np.zeros(1))[2:] for _ in range(3)]
    assert [e[:2] for e in ends] == [(False, False), (False, False), (False, True)]
    assert ends[-1][2]["termination"] == "time_limit" and ends[-1][2]["is_success"] is False
    env = StepLimit(Stub(length=3), max_steps=3)  # the env ends at the limit: not truncated
    env.reset(seed=0)
    *_, terminated, truncated, info = [env.step(np.zeros(1)) for _ in range(3)][-1]
    assert terminated and not truncated and "termination" not in info
    env.reset(seed=1)
    assert env.n_steps == 0
    with pytest.raises(ValueError, match="max_steps"):
        StepLimit(Stub(), max_steps=0)


def test_downsample_area_averages_blocks_rounding():
    env = Downsample(Stub(), factor=2)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == (2, 3, 3) and obs.dtype == np.uint8
    image = Stub().reset()[0].astype(np.float64)
    expected = np.rint(
        (image[0::2, 0::2] + image[0::2, 1::2] + image[1::2, 0::2] + image[1::2, 1::2]) / 4
    )
    assert np.array_equal(obs, expected)
    with pytest.raises(ValueError, match="factor"):
        Downsample(Stub(), factor=4)  # 6 is not a multiple of 4


def test_render_observation_returns_a_copy_of_the_latest_observation():
    env = RenderObservation(Stub(), "rgb_array")
    assert env.render() is None  # nothing to show before the first reset
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert np.array_equal(frame, obs) and frame is not obs
    obs, *_ = env.step(np.zeros(1))
    assert np.array_equal(env.render(), obs)
    silent = RenderObservation(Stub())
    silent.reset(seed=0)
    assert silent.render() is None and silent.render_mode is None


def test_hold_speed_gas_below_target_brake_above_it():
    env = steered()
    env.reset(seed=0)
    car = env.unwrapped.car
    car.hull.linearVelocity = (0.0, 29.0)  # 1 unit/s slow: gas 0.05
    assert np.allclose(env.action(np.array([3.0], np.float32)), [1.0, 0.05, 0.0])  # steer clipped
    car.hull.linearVelocity = (0.0, 10.0)  # far below: gas capped at 0.2
    assert np.allclose(env.action(np.array([-0.5])), [-0.5, 0.2, 0.0])
    car.hull.linearVelocity = (31.0, 0.0)  # within the band above the target: coast
    assert np.allclose(env.action(np.zeros(1)), [0.0, 0.0, 0.0])
    car.hull.linearVelocity = (0.0, -40.0)  # 10 units/s fast: brake 0.05 * 8
    assert np.allclose(env.action(np.zeros(1)), [0.0, 0.0, 0.4])


def test_hold_speed_and_state_image_need_the_physics_env():
    with pytest.raises(TypeError, match="CarRacingPhysics"):
        HoldSpeed(Stub(), target_speed=30.0)
    with pytest.raises(TypeError, match="CarRacingPhysics"):
        StateImage(Stub())
    with pytest.raises(ValueError, match="renderer"):
        StateImage(steered(), renderer="opengl")


def test_off_track_termination_reads_the_cross_track_distance():
    env = OffTrackTermination(steered(), max_cross_track=10.0)
    env.reset(seed=1)
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(np.ones(1, np.float32))  # hard right
        if terminated or truncated:
            break
    assert terminated and info["termination"] == "off_track" and info["is_success"] is False
    assert 10.0 < abs(info["expert_input"][0]) < 11.0  # ends on the first step past the line


def test_a_random_start_moves_the_car_along_the_track_reproducibly():
    env = make_env("dadagger/CarRacing-v0", action_repeat=3, obs_size=48)
    env.reset(seed=3)
    physics = env.unwrapped
    line = tuple(physics.car.hull.position)
    assert np.allclose(line, physics.track[0][2:4])
    starts = []
    for _ in range(2):
        env.reset(seed=3, options={"start": "random"})
        starts.append(tuple(physics.car.hull.position))
        assert min(np.hypot(*(np.array(t[2:4]) - starts[-1])) for t in physics.track) < 1e-3
    assert starts[0] == starts[1] and not np.allclose(starts[0], line)
    env.reset(seed=3)  # the default start again
    assert tuple(physics.car.hull.position) == line
    with pytest.raises(ValueError, match="start must be"):
        env.reset(seed=3, options={"start": "middle"})
