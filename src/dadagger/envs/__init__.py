"""Environment construction: our registered ids and ``make_env`` with clear errors for bad ids."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np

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
    gym.register(
        "dadagger/MetaWorld-v0",
        entry_point="dadagger.envs.metaworld:make_metaworld",
        max_episode_steps=500,
        disable_env_checker=True,  # Meta-World's observation bounds warn on every step
    )
    _REGISTERED = True


def make_env(env_id: str, **kwargs) -> gym.Env:
    register_envs()
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as exc:
        raise UserError(f"--env {env_id!r}: {exc}") from None
    except TypeError as exc:  # a keyword the env's constructor does not take
        raise UserError(f"--env-kwargs {kwargs}: {env_id} does not take them ({exc})") from None


def reset_reproduces(env_id: str, seed: int, **kwargs) -> bool:
    """Whether ``reset(seed=seed)`` gives the same first observation in a fresh env and in one
    reset before with another seed: what "a run is a pure function of its config and seed"
    needs of an env (Meta-World's MT1 fails it; ``dadagger/MetaWorld-v0`` passes)."""
    fresh, used = make_env(env_id, **kwargs), make_env(env_id, **kwargs)
    try:
        first, _ = fresh.reset(seed=seed)
        used.reset(seed=seed + 1)
        again, _ = used.reset(seed=seed)
        return _same(first, again)
    finally:
        fresh.close()
        used.close()


def warn_unless_reproducible(env_id: str, seed: int, **kwargs) -> None:
    """A warning naming the env where :func:`reset_reproduces` fails."""
    if not reset_reproduces(env_id, seed, **kwargs):
        warnings.warn(
            f"--env {env_id}: reset(seed={seed}) does not reproduce its first observation (a "
            "fresh env and a used one start apart), so this run is not a function of its config "
            "and seed alone",
            stacklevel=2,
        )


def _same(a: object, b: object) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(np.asarray(a), np.asarray(b))
