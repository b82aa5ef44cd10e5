"""Gymnasium's CarRacing physics, tracks and rewards without a camera: (steer, gas, brake) in,
the privileged record ``info["expert_input"]`` out (also the observation); the base of the chain."""

from __future__ import annotations

import math
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.box2d import car_dynamics as cd
from gymnasium.envs.box2d.car_racing import FPS, CarRacing

from dadagger.envs.car_racing.track import EXPERT_INPUT_FIELDS, CentreLine


class _Simulator(CarRacing):
    """Gymnasium's CarRacing without its per-step frame: the state image is drawn by a wrapper."""

    def _render(self, mode: str) -> None:
        return None


def end_episode(info: dict, reason: str) -> None:
    """Mark the step that ends an episode: ``info["termination"]`` and ``info["is_success"]``."""
    info["termination"] = reason
    info["is_success"] = reason == "lap_complete"


class CarRacingPhysics(gym.Env):
    """One car on one generated track; every physics step is one ``step``.

    Action: Gymnasium's continuous ``(steer, gas, brake)``, ``steer > 0`` right. Observation and
    ``info["expert_input"]`` (reset and every step): the record of ``EXPERT_INPUT_FIELDS``.
    ``info["progress"]`` (every step): the fraction of tiles visited. Ends (``terminated``):
    ``lap_complete`` (Gymnasium's rule: back on tile 0 after visiting ``lap_complete_percent``
    of the tiles; the only success) or ``off_playfield`` (Gymnasium's -100 reward).

    Reset options: ``start``: ``"line"`` (default: Gymnasium's start, tile 0) or ``"random"``
    (a tile drawn from the env's seeded generator, heading along the track: for roll-outs that
    should see the whole track; such an episode succeeds once every tile is visited, a full loop
    back to where it started).

    Examples:
        >>> env = CarRacingPhysics()
        >>> record, info = env.reset(seed=0)
        >>> record.shape, env.step(np.array([0.0, 0.1, 0.0]))[2]
        ((17,), False)
    """

    # gymnasium's Env declares metadata an instance attribute: ClassVar here would contradict it
    metadata = {"render_modes": [], "render_fps": FPS}  # noqa: RUF012

    def __init__(self, *, lap_complete_percent: float = 0.95) -> None:
        self.sim = _Simulator(lap_complete_percent=lap_complete_percent)
        self.action_space = spaces.Box(
            np.array([-1.0, 0.0, 0.0], np.float32), np.array([1.0, 1.0, 1.0], np.float32)
        )
        n = len(EXPERT_INPUT_FIELDS)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)

    @property
    def car(self) -> cd.Car:
        """The car of the episode (there is none before the first ``reset``)."""
        car = self.sim.car
        if car is None:
            raise RuntimeError("CarRacingPhysics: no car before the first reset()")
        return car

    @property
    def track(self) -> Sequence[tuple[float, float, float, float]]:
        return self.sim.track

    def speed(self) -> float:
        """The hull's speed (units/s), at full precision (the record holds it as float32)."""
        vx, vy = self.car.hull.linearVelocity
        return math.hypot(vx, vy)

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        options = dict(options or {})
        start = options.pop("start", "line")
        if start not in ("line", "random"):
            raise ValueError(f"reset option start must be 'line' or 'random', got {start!r}")
        self.sim.reset(seed=seed, options=options)
        if start == "random":  # the car Gymnasium placed on tile 0, moved to tile k
            k = int(self.np_random.integers(len(self.sim.track)))
            self.car.destroy()
            self.sim.car = cd.Car(self.sim.world, *self.sim.track[k][1:4])
        self.centre = CentreLine(np.array(self.sim.track)[:, 2:4])
        record = self._record()
        return record.copy(), {"expert_input": record}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        _, reward, terminated, _, sim_info = self.sim.step(np.asarray(action, dtype=np.float64))
        record = self._record()
        progress = self.sim.tile_visited_count / len(self.sim.track)
        info: dict = {"expert_input": record, "progress": progress}
        if terminated:
            end_episode(info, "lap_complete" if sim_info.get("lap_finished") else "off_playfield")
        return record.copy(), float(reward), bool(terminated), False, info

    def close(self) -> None:
        self.sim.close()

    def _record(self) -> np.ndarray:
        car = self.car
        hull = car.hull
        pose = (hull.position[0], hull.position[1], hull.angle)
        velocity = (hull.linearVelocity[0], hull.linearVelocity[1], hull.angularVelocity)
        wheel_angle = -car.wheels[0].joint.angle
        return self.centre.record(pose, velocity, wheel_angle)


def physics_under(env: gym.Env, who: str) -> CarRacingPhysics:
    """The ``CarRacingPhysics`` under ``env``'s wrappers; a TypeError naming ``who`` if none."""
    physics = env.unwrapped
    if not isinstance(physics, CarRacingPhysics):
        raise TypeError(f"{who} needs CarRacingPhysics underneath, got {physics}")
    return physics
