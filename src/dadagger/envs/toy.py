"""Tiny deterministic environments shipped for tests and demos; each runs thousands of steps/s.

PointMass (vector obs, Box action), Chain (vector obs, Discrete action), PixelPoint (image obs,
privileged expert input), Corridor (vector obs, Box action; `dadagger demo`'s task, where what
the learner must be taught is rare: the approach to a corner). Each refuses a step after its
episode ended, so a loop that acts on a terminal observation fails loudly.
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
            raise RuntimeError(
                f"{type(self).__name__}: step() after the episode ended; call reset()"
            )


class PointMass(_Toy):
    """Drive a point in the plane to the origin; success = within 0.15 of it when the episode
    ends."""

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


class Corridor(_Toy):
    """Steer a point at constant speed down a narrow corridor of straight segments joined by sharp
    corners, a new corridor each reset; leaving it ends the episode, reaching its end is success.

    Observation: ``[offset / half-width, heading, distance to the next corner, its angle]``, the
    offset and heading (rad) relative to the current segment, the distance clipped to [-1, 1];
    action: the turn rate in [-1, 1]; reward: progress along the centre line, 100 for the whole
    corridor. The banked walls pull the point back towards the centre line, so a straight forgives
    small mistakes; a corner does not: turning only once past it carries the point into the outer
    wall. The state lives in the current segment's frame; crossing a corner's bisector moves it
    into the next one's.
    """

    SPEED = 0.05  # units per step
    TURN = 0.2  # heading change per step at action 1 (rad)
    PULL = 0.1  # share of the way to the heading towards the centre line the walls give per step
    HALF_WIDTH = 0.15
    SEGMENTS = 5  # about 220 steps at full speed
    SEGMENT_LENGTH = (1.5, 3.0)
    CORNER = (0.8, 1.8)  # |angle| of a corner (rad)

    def __init__(self) -> None:
        self._high = np.array([1.0, np.pi, 1.0, np.pi], dtype=np.float32)
        self.observation_space = spaces.Box(-self._high, self._high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._start()
        rng = self.np_random
        self.lengths = rng.uniform(*self.SEGMENT_LENGTH, size=self.SEGMENTS)
        sides = rng.choice([-1.0, 1.0], size=self.SEGMENTS)
        self.corners = sides * rng.uniform(*self.CORNER, size=self.SEGMENTS)
        self.corners[-1] = 0.0  # the last segment ends at the goal
        # segment index, along it, across it (left +), heading relative to it
        self.k, self.u = 0, 0.0
        self.w = float(rng.uniform(-0.5, 0.5)) * self.HALF_WIDTH
        self.heading = float(rng.uniform(-0.3, 0.3))
        return self._obs(), {}

    def _position(self) -> float:
        """Arc length along the centre line of the point's projection on its segment."""
        return float(self.lengths[: self.k].sum() + np.clip(self.u, 0.0, self.lengths[self.k]))

    def _obs(self) -> np.ndarray:
        heading = (self.heading + np.pi) % (2 * np.pi) - np.pi
        distance = self.lengths[self.k] - self.u
        obs = [self.w / self.HALF_WIDTH, heading, distance, self.corners[self.k]]
        return np.clip(np.array(obs, dtype=np.float32), -self._high, self._high)

    def step(self, action):
        self._guard()
        before = self._position()
        turn = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        self.heading += self.TURN * turn
        self.heading += self.PULL * (_towards_centre(self.w) - self.heading)
        self.u += self.SPEED * np.cos(self.heading)
        self.w += self.SPEED * np.sin(self.heading)
        corner, end = self.corners[self.k], self.lengths[self.k]
        past = (self.u - end) * np.cos(corner / 2) + self.w * np.sin(corner / 2) > 0
        if self.k + 1 < self.SEGMENTS and past:  # into the next segment's frame
            du, dw = self.u - end, self.w
            self.u = du * np.cos(corner) + dw * np.sin(corner)
            self.w = -du * np.sin(corner) + dw * np.cos(corner)
            self.heading -= corner
            self.k += 1
        off = abs(self.w) > self.HALF_WIDTH
        arrived = self.k == self.SEGMENTS - 1 and self.u >= self.lengths[-1]
        self._done = off or arrived
        reward = 100.0 * (self._position() - before) / float(self.lengths.sum())
        # read at the episode's last step, whether it ends here or by the time limit
        return self._obs(), reward, self._done, False, {"is_success": bool(arrived and not off)}


def _towards_centre(offset: float) -> float:
    """The heading (rad, relative to the segment) that aims 0.3 units down the centre line."""
    return float(-np.arctan(offset / 0.3))


def corridor_expert(obs: np.ndarray) -> np.ndarray:
    """Pure pursuit: head for the point of the centre line 0.25 units ahead, round the next
    corner when it is nearer than that, asking only for what the walls' pull will not give."""
    lookahead = 0.25
    offset, heading = float(obs[0]) * Corridor.HALF_WIDTH, float(obs[1])
    distance, corner = float(obs[2]), float(obs[3])
    if distance >= lookahead:
        dx, dy = lookahead, -offset
    else:
        rest = lookahead - distance
        dx, dy = distance + rest * np.cos(corner), rest * np.sin(corner) - offset
    turn = np.arctan2(dy, dx) - heading - Corridor.PULL * (_towards_centre(offset) - heading)
    return np.array([np.clip(turn / Corridor.TURN, -1.0, 1.0)], dtype=np.float32)
