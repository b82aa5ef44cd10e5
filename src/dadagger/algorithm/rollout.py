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


def expert_driver(expert: Callable[[np.ndarray], np.ndarray], privileged: bool) -> Driver:
    """A driver that acts as ``expert`` answers for the observations, or for the expert inputs
    if it is ``privileged`` (then the roll-out must record them)."""

    def drive(obs: np.ndarray, expert_input: np.ndarray | None) -> np.ndarray:
        if not privileged:
            return expert(obs)
        if expert_input is None:
            raise ValueError("a privileged expert drives only with record_expert_input=True")
        return expert(expert_input)

    return drive


@dataclass(frozen=True)
class Steps:
    """What a recorded roll-out keeps beyond ``Episodes``: ``rewards (N,)``, ``terminated (N,)``,
    ``truncated (N,)`` of each step; ``final_obs (E, *obs_shape)``, the observation each episode
    ended on (never scored or labelled; Minari's episodes end with it), and ``seeds (E,)``, the
    reset seed of each episode."""

    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    final_obs: np.ndarray
    seeds: np.ndarray


@dataclass(frozen=True)
class Episodes:
    """``obs (N, *obs_shape)``, ``expert_input (N, ...)`` or None, ``actions (N, ...)`` executed;
    one entry per episode in ``returns``, ``lengths``, ``successes`` (None: env reports none) and
    ``terminated``, ``truncated`` (its last step's flags; both False where the runner cut it
    short; None: not played here)."""

    obs: np.ndarray
    expert_input: np.ndarray | None
    actions: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    successes: list[bool | None]
    steps: Steps | None = None
    terminated: np.ndarray | None = None
    truncated: np.ndarray | None = None

    @property
    def success_rate(self) -> float | None:
        known = [s for s in self.successes if s is not None]
        return float(np.mean(known)) if known else None

    def expert_inputs(self, privileged: bool) -> np.ndarray:
        """What an expert reads: ``expert_input`` for a privileged one (it must have been
        recorded), else ``obs``."""
        if not privileged:
            return self.obs
        if self.expert_input is None:
            raise ValueError("a privileged expert needs roll-outs recorded with expert_input")
        return self.expert_input


def run_episodes(
    envs: Sequence[gym.Env],
    driver: Driver,
    seeds: Sequence[int] | np.ndarray,
    *,
    record_expert_input: bool,
    record_steps: bool = False,
    max_steps: int | None = None,
    reset_options: dict | None = None,
) -> Episodes:
    """Play one episode per seed on ``envs`` (len(envs) at a time); ``driver(obs, expert_input)``
    gets the stacked inputs of the active envs and returns their actions. ``record_steps`` adds
    the per-step ``Steps`` (for ``record_rollouts``); nothing else changes with it. With
    ``max_steps`` (one env only, so "the first N steps" is well defined) play stops, mid-episode
    if need be, once that many states are recorded: the driver is never asked beyond them.
    ``reset_options`` go to every ``env.reset`` (Gymnasium's ``options``)."""
    if max_steps is not None and len(envs) != 1:
        raise ValueError("max_steps needs exactly one env")
    pending = list(enumerate(seeds))[::-1]
    slots: list[dict | None] = [None] * len(envs)
    done_eps: dict[int, dict] = {}

    def start(i: int) -> None:
        if not pending:
            slots[i] = None
            return
        ep, seed = pending.pop()
        obs, info = envs[i].reset(seed=int(seed), options=reset_options)
        slots[i] = {
            "ep": ep,
            "obs": obs,
            "info": info,
            "rec_obs": [],
            "rec_in": [],
            "acts": [],
            "ret": 0.0,
            "success": None,
            "steps": [],
            "seed": int(seed),
        }

    for i in range(len(envs)):
        start(i)
    recorded = 0
    while any(s is not None for s in slots) and recorded != max_steps:
        active = [(i, s) for i, s in enumerate(slots) if s is not None]
        obs = np.stack([s["obs"] for _, s in active])
        exp_in = (
            np.stack([s["info"]["expert_input"] for _, s in active])
            if record_expert_input
            else None
        )
        actions = driver(obs, exp_in)
        for j, (i, s) in enumerate(active):
            s["rec_obs"].append(s["obs"])
            s["acts"].append(actions[j])
            if exp_in is not None:
                s["rec_in"].append(exp_in[j])
            s["obs"], reward, terminated, truncated, s["info"] = envs[i].step(actions[j])
            s["ret"] += float(reward)
            recorded += 1
            if record_steps:
                s["steps"].append((float(reward), bool(terminated), bool(truncated)))
            if terminated or truncated or recorded == max_steps:
                s["success"] = episode_success(s["info"])
                s["end"] = (bool(terminated), bool(truncated))
                done_eps[s["ep"]] = s
                start(i)
    return _collect([done_eps[k] for k in sorted(done_eps)], record_expert_input, record_steps)


def episode_success(info: dict) -> bool | None:
    """An episode's success from its last info: Gymnasium's ``is_success``, else ``success``
    (Meta-World's), else None (the env says nothing)."""
    for key in ("is_success", "success"):
        if key in info:
            return bool(info[key])
    return None


def _collect(eps: list[dict], with_input: bool, with_steps: bool) -> Episodes:
    steps = None
    if with_steps:
        rewards, terminated, truncated = zip(
            *[step for e in eps for step in e["steps"]], strict=True
        )
        steps = Steps(
            rewards=np.array(rewards, np.float64),
            terminated=np.array(terminated, bool),
            truncated=np.array(truncated, bool),
            final_obs=np.stack([e["obs"] for e in eps]),
            seeds=np.array([e["seed"] for e in eps], np.int64),
        )
    return Episodes(
        obs=np.concatenate([np.asarray(e["rec_obs"]) for e in eps]),
        expert_input=np.concatenate([np.asarray(e["rec_in"]) for e in eps]) if with_input else None,
        actions=np.concatenate([np.asarray(e["acts"]) for e in eps]),
        returns=np.array([e["ret"] for e in eps]),
        lengths=np.array([len(e["rec_obs"]) for e in eps]),
        successes=[e["success"] for e in eps],
        steps=steps,
        terminated=np.array([e["end"][0] for e in eps], bool),
        truncated=np.array([e["end"][1] for e in eps], bool),
    )


def rollout_record(
    eps: Episodes, picked: np.ndarray, labels: np.ndarray | None, scores: np.ndarray
) -> dict[str, np.ndarray]:
    """A roll-out played with ``record_steps`` as flat columns (``rollouts/iter_NNNN.npz``): the
    ``Episodes`` and ``Steps`` fields, and per step ``queried`` (the expert was asked),
    ``expert_action`` (its answer; NaN where not asked) and ``scores`` (NaN where not scored),
    and per episode ``successes`` (1, 0, NaN where the env reports none)."""
    if eps.steps is None:
        raise ValueError("rollout_record needs episodes played with record_steps=True")
    queried = np.zeros(len(eps.obs), bool)
    queried[picked] = True
    expert_action = np.full(
        eps.actions.shape, np.nan, np.result_type(eps.actions.dtype, np.float32)
    )
    if labels is not None:
        expert_action[picked] = labels
    record = {
        "obs": eps.obs,
        "actions": eps.actions,
        "lengths": eps.lengths,
        "queried": queried,
        "expert_action": expert_action,
        "scores": np.asarray(scores, np.float64),
        "successes": np.array([np.nan if s is None else float(s) for s in eps.successes]),
        **{
            name: getattr(eps.steps, name)
            for name in ("rewards", "terminated", "truncated", "final_obs", "seeds")
        },
    }
    if eps.expert_input is not None:
        record["expert_input"] = eps.expert_input
    return record
