"""Every draw of a run keyed by (seed, iteration, phase), and the seeds of its episodes: a resumed
run draws exactly what an uninterrupted one would, whatever came before in the process.

Episode seeds split three ways: evaluation ``[eval_seed, eval_seed + eval_episodes)``, test (the
``test_episodes`` just below ``eval_seed``), and roll-outs, drawn above the evaluation seeds.
"""

from __future__ import annotations

import numpy as np
import torch

from dadagger.config import EvalConfig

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


def rollout_seeds(cfg: EvalConfig, seed: int, iteration: int, n: int) -> np.ndarray:
    """The ``n`` reset seeds of ``iteration``'s roll-out in the run of ``seed``, disjoint from
    the evaluation and test seeds of ``cfg``."""
    low = cfg.eval_seed + cfg.eval_episodes
    return rng(seed, iteration, "rollout").integers(low, 2**31 - 1, size=n)


def eval_seeds(cfg: EvalConfig) -> range:
    return range(cfg.eval_seed, cfg.eval_seed + cfg.eval_episodes)


def held_out_seeds(cfg: EvalConfig) -> range:
    """The test episodes' seeds (the final policy's unseen episodes): below the evaluation's."""
    return range(cfg.eval_seed - cfg.test_episodes, cfg.eval_seed)
