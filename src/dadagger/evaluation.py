"""Measuring a policy or an expert on seeded episodes, outside the loop."""

from __future__ import annotations

import numpy as np

from dadagger.envs import make_env
from dadagger.experts import CheckedExpert, open_expert
from dadagger.rollout import expert_driver, run_episodes


def evaluate_expert(
    env_id: str,
    spec: str,
    *,
    episodes: int,
    seed: int,
    num_envs: int = 4,
    timeout: float | None = 600.0,
    env_kwargs: dict | None = None,
    trust_pickle: bool = False,
) -> dict:
    """The expert drives ``episodes`` episodes with reset seeds ``seed, seed+1, ...`` (in a child
    process killed after ``timeout`` seconds without an answer; None: here, with no limit)."""
    raw = open_expert(spec, timeout=timeout, trust_pickle=trust_pickle)
    try:
        envs = [
            make_env(env_id, **(env_kwargs or {})) for _ in range(max(1, min(num_envs, episodes)))
        ]
        expert = CheckedExpert(raw, envs[0].action_space, spec=spec)
        eps = run_episodes(
            envs,
            expert_driver(expert, expert.uses_privileged),
            range(seed, seed + episodes),
            record_expert_input=expert.uses_privileged,
        )
    finally:
        if hasattr(raw, "close"):
            raw.close()
    return {
        "env": env_id,
        "env_kwargs": env_kwargs or {},
        "expert": spec,
        "episodes": episodes,
        "seed": seed,
        "return_mean": float(np.mean(eps.returns)),
        "return_std": float(np.std(eps.returns)),
        "success_rate": eps.success_rate,
        "episode_length_mean": float(np.mean(eps.lengths)),
        "returns": [float(r) for r in eps.returns],
    }
