"""Fitting the learner on the aggregated dataset: minibatch training with dropout on, a held-out
validation split, and the weights of the best validation epoch restored at the end.
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from dadagger.config import RunConfig
from dadagger.learner import Learner


def fit(learner: Learner, obs: np.ndarray, actions: np.ndarray, cfg: RunConfig,
        rng: np.random.Generator) -> tuple[float, float]:
    """Train ``learner.net`` in place; returns (train loss, validation loss) of the kept weights.

    Randomness (split, shuffles, dropout masks, and the init of a scratch net) all comes from
    ``rng``, so a fit is a pure function of its inputs.
    """
    torch.manual_seed(int(rng.integers(2**63 - 1)))
    if cfg.fit == "scratch":
        learner.net = learner.new_net()
    net, coding = learner.net, learner.coding
    n = len(obs)
    if n == 0:
        return float("nan"), float("nan")
    perm = rng.permutation(n)
    n_val = int(round(cfg.val_fraction * n)) if n >= 10 else 0
    val_idx, train_idx = perm[:n_val], perm[n_val:]
    obs_t = torch.as_tensor(obs)
    targets = coding.targets(actions)
    if not net.image and cfg.normalize_obs:
        x = obs_t[train_idx].double()
        net.obs_mean.copy_(x.mean(dim=0).float())
        net.obs_std.copy_(x.std(dim=0, unbiased=False).clamp_min(1e-6).float() if len(x) > 1 else torch.ones_like(net.obs_std))
    weights = _class_weights(targets[train_idx], coding.classes) if cfg.class_weighting and coding.classes else None
    opt = (torch.optim.Adam if cfg.optimizer == "adam" else torch.optim.SGD)(
        net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    best = (float("inf"), float("nan"), copy.deepcopy(net.state_dict()))
    for _ in range(cfg.epochs):
        net.train()
        order = train_idx[rng.permutation(len(train_idx))]
        total = 0.0
        for start in range(0, len(order), cfg.batch_size):
            batch = order[start:start + cfg.batch_size]
            loss = coding.loss(net(obs_t[batch]), targets[batch], weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.item() * len(batch)
        train_loss = total / len(order) / net.members
        val_loss = _loss(learner, obs_t[val_idx], targets[val_idx], weights) if n_val else train_loss
        if val_loss <= best[0]:
            best = (val_loss, train_loss, copy.deepcopy(net.state_dict()))
    net.load_state_dict(best[2])
    return best[1], best[0] if n_val else float("nan")


@torch.no_grad()
def _loss(learner: Learner, obs: torch.Tensor, targets: torch.Tensor, weights: torch.Tensor | None) -> float:
    learner.net.eval()
    total = 0.0
    for start in range(0, len(obs), 1024):
        out = learner.net(obs[start:start + 1024])
        total += float(learner.coding.loss(out, targets[start:start + 1024], weights)) * len(out[0])
    return total / len(obs) / learner.net.members


def _class_weights(targets: torch.Tensor, classes: int) -> torch.Tensor:
    counts = torch.bincount(targets.reshape(-1), minlength=classes).float()
    return 1.0 / (counts + 1.0) * (classes / (1.0 / (counts + 1.0)).sum())
