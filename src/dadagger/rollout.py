"""Episodes over several environments stepped together, with batched inference.

Every episode starts with an explicit seeded reset (no autoreset), and only states on which the
driver's action was executed are recorded: a terminal observation is never recorded, so it can
never be scored or labelled. Recorded data is ordered by episode, whatever the batching.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

Driver = Callable[[np.ndarray, np.ndarray | None], np.ndarray]


@dataclass(frozen=True)
class Episodes:
    """``obs (N, *obs_shape)``, ``expert_input (N, ...)`` or None, ``actions (N, ...)`` executed;
    one entry per episode in ``returns``, ``lengths``, ``successes`` (None: env reports none)."""

    obs: np.ndarray
    expert_input: np.ndarray | None
    actions: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    successes: list[bool | None]

    @property
    def success_rate(self) -> float | None:
        known = [s for s in self.successes if s is not None]
        return float(np.mean(known)) if known else None


def run_episodes(envs: Sequence[gym.Env], driver: Driver, seeds: Sequence[int], *,
                 record_expert_input: bool) -> Episodes:
    """Play one episode per seed on ``envs`` (len(envs) at a time); ``driver(obs, expert_input)``
    gets the stacked inputs of the active envs and returns their actions."""
    pending = list(enumerate(seeds))[::-1]
    slots: list[dict | None] = [None] * len(envs)
    done_eps: dict[int, dict] = {}

    def start(i: int) -> None:
        if not pending:
            slots[i] = None
            return
        ep, seed = pending.pop()
        obs, info = envs[i].reset(seed=int(seed))
        slots[i] = {"ep": ep, "obs": obs, "info": info, "rec_obs": [], "rec_in": [], "acts": [],
                    "ret": 0.0, "success": None}

    for i in range(len(envs)):
        start(i)
    while any(s is not None for s in slots):
        active = [i for i, s in enumerate(slots) if s is not None]
        obs = np.stack([slots[i]["obs"] for i in active])
        exp_in = np.stack([slots[i]["info"]["expert_input"] for i in active]) if record_expert_input else None
        actions = driver(obs, exp_in)
        for j, i in enumerate(active):
            s = slots[i]
            s["rec_obs"].append(s["obs"])
            s["acts"].append(actions[j])
            if record_expert_input:
                s["rec_in"].append(exp_in[j])
            s["obs"], reward, terminated, truncated, s["info"] = envs[i].step(actions[j])
            s["ret"] += float(reward)
            if terminated or truncated:
                if "is_success" in s["info"]:
                    s["success"] = bool(s["info"]["is_success"])
                done_eps[s["ep"]] = s
                start(i)
    return _collect([done_eps[k] for k in range(len(seeds))], record_expert_input)


def _collect(eps: list[dict], with_input: bool) -> Episodes:
    return Episodes(
        obs=np.concatenate([np.asarray(e["rec_obs"]) for e in eps]),
        expert_input=np.concatenate([np.asarray(e["rec_in"]) for e in eps]) if with_input else None,
        actions=np.concatenate([np.asarray(e["acts"]) for e in eps]),
        returns=np.array([e["ret"] for e in eps]),
        lengths=np.array([len(e["rec_obs"]) for e in eps]),
        successes=[e["success"] for e in eps],
    )
