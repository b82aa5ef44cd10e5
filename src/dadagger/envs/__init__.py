"""Environment construction: our registered ids and ``make_env`` with clear errors for bad ids."""

from __future__ import annotations

import gymnasium as gym

from dadagger.errors import UserError

_REGISTERED = False


def register_envs() -> None:
    """Register the ``dadagger/...`` ids with Gymnasium (idempotent)."""
    global _REGISTERED
    if _REGISTERED:
        return
    gym.register(
        "dadagger/PointMass-v0", entry_point="dadagger.envs.toy:PointMass", max_episode_steps=30
    )
    gym.register("dadagger/Chain-v0", entry_point="dadagger.envs.toy:Chain", max_episode_steps=30)
    gym.register(
        "dadagger/Corridor-v0", entry_point="dadagger.envs.toy:Corridor", max_episode_steps=400
    )
    gym.register(
        "dadagger/PixelPoint-v0", entry_point="dadagger.envs.toy:PixelPoint", max_episode_steps=20
    )
    gym.register("dadagger/CarRacing-v0", entry_point="dadagger.envs.car_racing:make_car_racing")
    _REGISTERED = True


def make_env(env_id: str, **kwargs) -> gym.Env:
    register_envs()
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as exc:
        raise UserError(f"--env {env_id!r}: {exc}") from None
    except TypeError as exc:  # a keyword the env's constructor does not take
        raise UserError(f"--env-kwargs {kwargs}: {env_id} does not take them ({exc})") from None
