"""The wrappers that turn ``CarRacingPhysics`` into ``dadagger/CarRacing-v0``, one change each:
steering with a speed holder, off-track end, step limit, action repeat, camera, downsampling."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.box2d.car_racing import STATE_H, STATE_W

from dadagger.envs.car_racing.physics import end_episode, physics_under
from dadagger.envs.car_racing.raster import FastRenderer
from dadagger.envs.car_racing.reference import gymnasium_frame

RENDERERS = ("fast", "gymnasium")
StepResult = tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]


class HoldSpeed(gym.ActionWrapper):
    """Steering-only actions ``Box(-1, 1, (1,))``; gas and brake from a proportional speed holder.

    Gas is ``gain`` per unit/s below ``target_speed``, capped at ``max_gas``; brake the same gain,
    only above ``target_speed + band``, capped at ``max_brake``. The wrapped env must be (or wrap)
    ``CarRacingPhysics``: the holder reads the car's speed before each physics step.
    """

    def __init__(
        self,
        env: gym.Env,
        target_speed: float,
        *,
        gain: float = 0.05,
        max_gas: float = 0.2,
        max_brake: float = 0.5,
        band: float = 2.0,
    ) -> None:
        super().__init__(env)
        self.physics = physics_under(env, "HoldSpeed")
        self.target_speed, self.gain, self.band = target_speed, gain, band
        self.max_gas, self.max_brake = max_gas, max_brake
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def action(self, action: np.ndarray) -> np.ndarray:
        steer = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        error = self.target_speed - self.physics.speed()
        gas = float(np.clip(self.gain * error, 0.0, self.max_gas))
        brake = float(np.clip(-self.gain * (error + self.band), 0.0, self.max_brake))
        return np.array([steer, gas, brake])


class OffTrackTermination(gym.Wrapper):
    """End the episode (``off_track``, no extra penalty) once the car's centre is more than
    ``max_cross_track`` units from the centre line (``|info["expert_input"][0]|``)."""

    def __init__(self, env: gym.Env, max_cross_track: float) -> None:
        super().__init__(env)
        self.max_cross_track = max_cross_track

    def step(self, action: Any) -> StepResult:
        obs, reward, terminated, truncated, info = self.env.step(action)
        cross_track = abs(float(info["expert_input"][0]))
        if not (terminated or truncated) and cross_track > self.max_cross_track:
            terminated = True
            end_episode(info, "off_track")
        return obs, reward, terminated, truncated, info


class StepLimit(gym.Wrapper):
    """Truncate (``time_limit``) at ``max_steps`` steps of the wrapped env, unless that step
    already ended the episode (unlike ``gymnasium.wrappers.TimeLimit``, which sets both)."""

    def __init__(self, env: gym.Env, max_steps: int) -> None:
        super().__init__(env)
        if max_steps < 1:
            raise ValueError(f"max_steps must be positive, got {max_steps}")
        self.max_steps, self.n_steps = max_steps, 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self.n_steps = 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> StepResult:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.n_steps += 1
        if not (terminated or truncated) and self.n_steps >= self.max_steps:
            truncated = True
            end_episode(info, "time_limit")
        return obs, reward, terminated, truncated, info


class ActionRepeat(gym.Wrapper):
    """Apply each action for ``repeat`` steps of the wrapped env, or until one ends the episode:
    the rewards summed, the last step's observation and info."""

    def __init__(self, env: gym.Env, repeat: int) -> None:
        super().__init__(env)
        if repeat < 1:
            raise ValueError(f"repeat must be >= 1, got {repeat}")
        self.repeat = repeat

    def step(self, action: Any) -> StepResult:
        total = 0.0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


class StateImage(gym.ObservationWrapper):
    """Observe the 96x96x3 state image of the car now, drawn by ``renderer``: ``"fast"`` (numpy,
    ``raster.py``) or ``"gymnasium"`` (Gymnasium's pygame code, ``reference.py``; slow).

    Gymnasium's camera without the first second's zoom-in (those frames never recur later in an
    episode) and without the indicator bar and score (the bar shows the steering angle and yaw
    rate, a shortcut a cloned policy could copy instead of reading the road). Outside
    ``ActionRepeat``, it draws one frame per action, not per physics step.
    """

    def __init__(self, env: gym.Env, renderer: str = "fast") -> None:
        super().__init__(env)
        if renderer not in RENDERERS:
            raise ValueError(f"renderer must be 'fast' or 'gymnasium', got {renderer!r}")
        self.physics = physics_under(env, "StateImage")
        self.renderer = renderer
        self.raster = FastRenderer() if renderer == "fast" else None
        self.observation_space = spaces.Box(0, 255, shape=(STATE_H, STATE_W, 3), dtype=np.uint8)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        if self.raster is not None:
            self.raster.set_road(self.physics.sim.road_poly)
        return self.observation(obs), info

    def observation(self, observation: Any) -> np.ndarray:
        sim = self.physics.sim
        return self.raster.draw_sim(sim) if self.raster is not None else gymnasium_frame(sim)


class Downsample(gym.ObservationWrapper):
    """Area-average ``factor`` x ``factor`` pixel blocks of an (H, W, C) uint8 image, rounded
    (like Gymnasium's own downscale); H and W must be multiples of ``factor``."""

    def __init__(self, env: gym.Env, factor: int) -> None:
        super().__init__(env)
        image_shape = env.observation_space.shape
        if image_shape is None or len(image_shape) != 3:
            raise ValueError(f"Downsample needs (H, W, C) images, got shape {image_shape}")
        h, w, c = image_shape
        if factor < 1 or h % factor or w % factor:
            raise ValueError(f"factor must divide the image size {h}x{w}, got {factor}")
        self.factor = factor
        self.out_shape = (h // factor, w // factor, c)
        self.observation_space = spaces.Box(0, 255, shape=self.out_shape, dtype=np.uint8)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        f, (h, w, c) = self.factor, self.out_shape
        blocks = observation.reshape(h, f, w, f, c).mean(axis=(1, 3))
        return np.rint(blocks).astype(np.uint8)


class RenderObservation(gym.Wrapper):
    """``render()`` with ``render_mode="rgb_array"``: a copy of the latest observation (what the
    policy sees); with no render mode, nothing."""

    def __init__(self, env: gym.Env, render_mode: str | None = None) -> None:
        super().__init__(env)
        self.metadata = {**env.metadata, "render_modes": ["rgb_array"]}
        self._render_mode, self._obs = render_mode, None

    # read-only, as Gymnasium's own Wrapper.render_mode (a property over Env's plain attribute)
    @property
    def render_mode(self) -> str | None:  # type: ignore[override]
        return self._render_mode

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._obs, info = self.env.reset(**kwargs)
        return self._obs, info

    def step(self, action: Any) -> StepResult:
        self._obs, reward, terminated, truncated, info = self.env.step(action)
        return self._obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._obs is None:
            return None
        return self._obs.copy()
