"""Measuring a policy or an expert on seeded episodes, outside the loop: an expert on its own,
after a run's last iteration its final policy on unseen test episodes and the one-shot refit,
and the one-shot refits at fixed label counts (``oneshot_labels``) as the loop reaches them."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import torch

from dadagger.algorithm.rollout import Episodes, expert_driver, run_episodes
from dadagger.algorithm.seeding import eval_seeds, held_out_seeds, rng, seed_torch
from dadagger.config import EvalConfig
from dadagger.envs import make_env
from dadagger.experts import CheckedExpert, open_expert
from dadagger.storage.runstate import RunState

if TYPE_CHECKING:
    from dadagger.algorithm.loop import Loop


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


def stale(
    state: RunState, name: Literal["test", "oneshot"], cfg: EvalConfig, iterations: int
) -> bool:
    """Whether the run's ``test`` / ``oneshot`` record is missing, or from another final
    iteration than ``iterations`` or another test episode count (a run extended, or resumed with
    another ``test_episodes``)."""
    record = getattr(state, name) or {}
    tests = len(record.get("returns" if name == "test" else "test_returns", []))
    return record.get("iteration") != iterations or tests != cfg.test_episodes


def final_test(loop: Loop) -> dict[str, Any]:
    """The final policy on ``test_episodes`` further unseen episodes (seeds below eval_seed)."""
    cfg, start = loop.cfg, time.perf_counter()
    seed_torch(cfg.seed, cfg.iterations, "test")
    ev = loop.episodes(held_out_seeds(loop.eval_cfg), loop.learner_drives)
    return {"iteration": cfg.iterations, **_numbers(ev, ""), "seconds": time.perf_counter() - start}


def oneshot(loop: Loop) -> dict[str, Any]:
    """The paper's dataset-construction check: a fresh learner, fitted once on the final
    dataset, evaluated on the evaluation seeds (and on the test seeds, if any)."""
    from dadagger.learner.training import fit

    cfg, start, after = loop.cfg, time.perf_counter(), loop.cfg.iterations + 1
    seed_torch(cfg.seed, after, "rollout")  # its init
    fresh = loop.new_learner()
    obs, actions = loop.store.columns["obs"], loop.store["action"]
    train_loss, val_loss = fit(fresh, obs, actions, loop.fit_cfg, rng(cfg.seed, after, "fit"))
    seed_torch(cfg.seed, after, "eval")

    def drives(obs: np.ndarray, _: np.ndarray | None) -> np.ndarray:
        return fresh.act(obs)

    record = {
        "iteration": cfg.iterations,
        "dataset_size": len(loop.store),
        "train_loss": train_loss,
        "val_loss": val_loss,
        **_numbers(loop.episodes(eval_seeds(loop.eval_cfg), drives), "eval_"),
    }
    if cfg.test_episodes:
        seed_torch(cfg.seed, after, "test")
        record |= _numbers(loop.episodes(held_out_seeds(loop.eval_cfg), drives), "test_")
    return {**record, "seconds": time.perf_counter() - start}


def shot(loop: Loop, rows: np.ndarray, iteration: int) -> dict[str, Any]:
    """A fresh learner fitted once on the dataset's ``rows`` (the first ``len(rows)`` labels
    the run bought), evaluated on the evaluation seeds. Its draws (init, split, shuffles,
    masks) are keyed by the label count, not the iteration: every rule of a seed fits at a
    count with the same draws, so the rules' one-shot returns differ by their datasets only."""
    from dadagger.learner.training import fit

    cfg, start, labels = loop.cfg, time.perf_counter(), len(rows)
    draws = rng(cfg.seed, labels, "shot")
    fresh = loop.new_learner()
    order = np.sort(rows)
    obs, actions = loop.store.columns["obs"].take(order), loop.store["action"][order]
    train_loss, val_loss = fit(fresh, obs, actions, loop.fit_cfg, draws)
    torch.manual_seed(int(draws.integers(2**63 - 1)))

    def drives(obs: np.ndarray, _: np.ndarray | None) -> np.ndarray:
        return fresh.act(obs)

    return {
        "labels": labels,
        "iteration": iteration,
        "train_loss": train_loss,
        "val_loss": val_loss,
        **_numbers(loop.episodes(eval_seeds(loop.eval_cfg), drives), "eval_"),
        "seconds": time.perf_counter() - start,
    }


def _numbers(ev: Episodes, prefix: str) -> dict[str, Any]:
    return {
        f"{prefix}return_mean": float(np.mean(ev.returns)) if len(ev.returns) else None,
        f"{prefix}return_std": float(np.std(ev.returns)),
        f"{prefix}success_rate": ev.success_rate,
        f"{prefix}returns": [float(r) for r in ev.returns],
    }
