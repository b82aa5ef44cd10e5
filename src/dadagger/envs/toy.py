"""Tiny deterministic environments shipped for tests and demos; each runs thousands of steps/s.

PointMass (vector obs, Box action), Chain (vector obs, Discrete action), PixelPoint (image obs,
privileged expert input). Each refuses a step after its episode ended, so a loop that acts on a
terminal observation fails loudly.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class _Toy(gym.Env):
    def _start(self) -> None:
        self._done = False

    def _guard(self) -> None:
        if self._done:
            raise RuntimeError(f"{type(self).__name__}: step() after the episode ended; call reset()")


class PointMass(_Toy):
    """Drive a point in the plane to the origin; success = within 0.15 of it when the episode ends."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._start()
        self.pos = self.np_random.uniform(-1.0, 1.0, size=2).astype(np.float32)
        return self.pos.copy(), {}

    def step(self, action):
        self._guard()
        self.pos = (self.pos + 0.2 * np.clip(action, -1.0, 1.0)).astype(np.float32)
        dist = float(np.linalg.norm(self.pos))
        terminated = dist > 1.9
        self._done = terminated
        # read at the episode's last step, whether it ends by termination or by the time limit
        info = {"is_success": dist < 0.15}
        return np.clip(self.pos, -2, 2), -dist, terminated, False, info


def point_mass_expert(obs: np.ndarray) -> np.ndarray:
    """Proportional controller towards the origin (a plain one-observation function)."""
    return np.clip(-2.5 * np.asarray(obs, dtype=np.float32), -1.0, 1.0)


class Chain(_Toy):
    """Walk along [0, 1] to a target given in the observation; actions: 0 left, 1 stay, 2 right."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._start()
        self.pos, self.target = self.np_random.uniform(0.0, 1.0, size=2)
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        return np.array([self.pos, self.target], dtype=np.float32)

    def step(self, action):
        self._guard()
        self.pos = float(np.clip(self.pos + 0.05 * (int(action) - 1), 0.0, 1.0))
        return self._obs(), -abs(self.pos - self.target), False, False, {}


def chain_expert(obs: np.ndarray) -> int:
    gap = float(obs[1] - obs[0])
    return 1 if abs(gap) < 0.025 else (2 if gap > 0 else 0)


class PixelPoint(_Toy):
    """Keep a dot centred from a 16x16 image; the expert reads the true position (privileged)."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0, 255, shape=(16, 16, 3), dtype=np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._start()
        self.x = float(self.np_random.uniform(-0.9, 0.9))
        return self._obs(), self._info()

    def _info(self) -> dict:
        return {"expert_input": np.array([self.x], dtype=np.float32)}

    def _obs(self) -> np.ndarray:
        img = np.zeros((16, 16, 3), dtype=np.uint8)
        col = int(np.clip(round((self.x + 1) / 2 * 15), 0, 15))
        img[6:10, col, :] = 255
        return img

    def step(self, action):
        self._guard()
        self.x = float(self.x + 0.3 * float(np.clip(action[0], -1, 1)) + 0.1 * np.sin(5 * self.x))
        terminated = abs(self.x) > 1.0
        self._done = terminated
        info = self._info() | ({"is_success": False} if terminated else {})
        return self._obs(), -abs(self.x), terminated, False, info


def pixel_point_expert(expert_input: np.ndarray) -> np.ndarray:
    return np.clip(-2.0 * np.asarray(expert_input, dtype=np.float32), -1.0, 1.0)
