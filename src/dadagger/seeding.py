"""Every draw of a run keyed by (seed, iteration, phase), and the seeds of its episodes: a resumed
run draws exactly what an uninterrupted one would, whatever came before in the process.

Episode seeds split three ways: evaluation ``[eval_seed, eval_seed + eval_episodes)``, test (the
``test_episodes`` just below ``eval_seed``), and roll-outs, drawn above the evaluation seeds.
"""

from __future__ import annotations

import numpy as np
import torch

from dadagger.config import RunConfig

PHASES = {
    "rollout": 1,
    "select": 2,
    "fit": 3,
    "score": 4,
    "eval": 5,
    "query": 6,
    "test": 7,
    "init": 8,
    "shot": 9,  # keyed by the label count, not the iteration (evaluation.shot)
}


def rng(seed: int, iteration: int, phase: str) -> np.random.Generator:
    """The generator of ``phase`` in ``iteration`` (a name of ``PHASES``)."""
    return np.random.default_rng([seed, iteration, PHASES[phase]])


def seed_torch(seed: int, iteration: int, phase: str) -> None:
    """Seed torch (dropout masks, inits) for ``phase`` of ``iteration``."""
    torch.manual_seed(int(rng(seed, iteration, phase).integers(2**63 - 1)))


def rollout_seeds(cfg: RunConfig, iteration: int, n: int | None = None) -> np.ndarray:
    """The reset seeds of ``iteration``'s roll-out (``n``, else ``rollout_episodes``, of them),
    disjoint from the evaluation and test seeds."""
    low = cfg.eval_seed + cfg.eval_episodes
    return rng(cfg.seed, iteration, "rollout").integers(
        low, 2**31 - 1, size=n or cfg.rollout_episodes
    )


def eval_seeds(cfg: RunConfig) -> range:
    return range(cfg.eval_seed, cfg.eval_seed + cfg.eval_episodes)


def held_out_seeds(cfg: RunConfig) -> range:
    """The test episodes' seeds (the final policy's unseen episodes): below the evaluation's."""
    return range(cfg.eval_seed - cfg.test_episodes, cfg.eval_seed)
