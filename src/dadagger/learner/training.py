"""Fitting the learner on the aggregated dataset: minibatch training with dropout on, a held-out
validation split, and the weights of the best validation epoch restored at the end.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Callable
from typing import Protocol

import numpy as np
import torch

from dadagger.config import FitConfig
from dadagger.learner.model import Learner

MEMORY_BUDGET_BYTES = 2 << 30  # observations up to this size are read into memory once per fit


class Rows(Protocol):
    """Observations read on demand (``data.Column``): ``take(rows)`` returns those rows in order."""

    @property
    def nbytes(self) -> int: ...

    def __len__(self) -> int: ...

    def take(self, rows: np.ndarray) -> np.ndarray: ...


def fit(
    learner: Learner,
    obs: np.ndarray | Rows,
    actions: np.ndarray,
    cfg: FitConfig,
    rng: np.random.Generator,
) -> tuple[float, float]:
    """Train ``learner.net`` in place; returns (train loss, validation loss) of the kept weights.

    Randomness (split, shuffles, dropout masks, and the init of a fresh net) all comes from
    ``rng``, so a fit is a pure function of its inputs. ``fit=finetune`` starts from the weights
    of the learner's last fit (a first fit starts fresh, as a scratch one) for ``finetune_epochs``;
    ``patience`` stops a fit early; a ``learner.bootstrap`` ensemble's members each fit their own
    resample of the training split. ``obs`` larger than ``MEMORY_BUDGET_BYTES`` is read from
    disk a minibatch at a time: the same rows in the same order, so the same fit.
    """
    torch.manual_seed(int(rng.integers(2**63 - 1)))
    warm = cfg.fit == "finetune" and learner.fitted
    if not warm:
        learner.net = learner.new_net()
    net, coding, device = learner.net, learner.coding, learner.device
    n = len(obs)
    if n == 0:
        return float("nan"), float("nan")
    perm = rng.permutation(n)
    n_val = round(cfg.val_fraction * n) if n >= 10 else 0
    val_idx, train_idx = perm[:n_val], perm[n_val:]
    batches = math.ceil(len(train_idx) / cfg.batch_size)
    if warm and cfg.finetune_epochs is not None:
        epochs = cfg.finetune_epochs
    else:
        epochs = cfg.epochs_of(batches, net.image)
    rows = _rows(obs, device)
    targets = coding.targets(actions).to(device)
    if not net.image and cfg.normalize_obs:
        x = rows(train_idx).double()
        net.obs_mean.copy_(x.mean(dim=0).float())
        net.obs_std.copy_(
            x.std(dim=0, unbiased=False).clamp_min(1e-6).float()
            if len(x) > 1
            else torch.ones_like(net.obs_std)
        )
    weights = (
        _class_weights(targets[train_idx], coding.classes)
        if cfg.class_weighting and coding.classes
        else None
    )
    resampled = _bootstrap(n, train_idx, net.members, rng).to(device) if learner.bootstrap else None
    opt = (torch.optim.Adam if cfg.optimizer == "adam" else torch.optim.SGD)(
        net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay
    )
    schedule = (
        torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs * batches)
        if cfg.schedule(net.image) == "cosine"
        else None
    )
    best, stale = (float("inf"), float("nan"), copy.deepcopy(net.state_dict())), 0
    val_idx_t = torch.as_tensor(val_idx, device=device)
    for _ in range(epochs):
        net.train()
        order = torch.as_tensor(train_idx[rng.permutation(len(train_idx))], device=device)
        total = torch.zeros((), dtype=torch.float64, device=device)  # no per-batch device sync
        for start in range(0, len(order), cfg.batch_size):
            batch = order[start : start + cfg.batch_size]
            with _autocast(cfg.precision, device):
                out = net(rows(batch))
            loss = coding.loss(
                out.float(),
                targets[batch],
                weights,
                None if resampled is None else resampled[:, batch],
            )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if schedule is not None:
                schedule.step()
            total += loss.detach().double() * len(batch)
        train_loss = float(total) / len(order) / net.members
        val_loss = (
            _loss(learner, rows, val_idx_t, targets[val_idx_t], weights) if n_val else train_loss
        )
        if val_loss <= best[0]:
            best, stale = (val_loss, train_loss, copy.deepcopy(net.state_dict())), 0
        else:
            stale += 1
            if cfg.patience is not None and stale >= cfg.patience:
                break
    net.load_state_dict(best[2])
    learner.fitted = True
    return best[1], best[0] if n_val else float("nan")


def _rows(
    obs: np.ndarray | Rows, device: torch.device
) -> Callable[[torch.Tensor | np.ndarray], torch.Tensor]:
    """``rows(indices)``: those observations as a tensor on ``device``; from memory (the whole
    column read once) when it fits ``MEMORY_BUDGET_BYTES``, else from disk on each call."""
    if isinstance(obs, np.ndarray) or obs.nbytes <= MEMORY_BUDGET_BYTES:
        obs_t = torch.as_tensor(
            obs if isinstance(obs, np.ndarray) else obs.take(np.arange(len(obs)))
        ).to(device)
        return lambda idx: obs_t[idx]
    return lambda idx: torch.as_tensor(obs.take(torch.as_tensor(idx).cpu().numpy())).to(device)


def _autocast(precision: str, device: torch.device):
    """bf16 autocast for the training passes (weights, optimiser state and loss stay fp32)."""
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


@torch.no_grad()
def _loss(
    learner: Learner,
    rows: Callable[[torch.Tensor], torch.Tensor],
    idx: torch.Tensor,
    targets: torch.Tensor,
    weights: torch.Tensor | None,
) -> float:
    learner.net.eval()
    total = 0.0
    for start in range(0, len(idx), 1024):
        out = learner.net(rows(idx[start : start + 1024]))
        total += float(learner.coding.loss(out, targets[start : start + 1024], weights)) * len(
            out[0]
        )
    return total / len(idx) / learner.net.members


def _bootstrap(
    n: int, train_idx: np.ndarray, members: int, rng: np.random.Generator
) -> torch.Tensor:
    """``(members, n)``: how often each member's bootstrap resample of the training split holds
    each sample (0 for validation samples), so each member fits its own resample."""
    counts = torch.zeros(members, n)
    draws = rng.multinomial(
        len(train_idx), np.full(len(train_idx), 1.0 / len(train_idx)), size=members
    )
    counts[:, train_idx] = torch.as_tensor(draws, dtype=torch.float32)
    return counts


def _class_weights(targets: torch.Tensor, classes: int) -> torch.Tensor:
    counts = torch.bincount(targets.reshape(-1), minlength=classes).float()
    return 1.0 / (counts + 1.0) * (classes / (1.0 / (counts + 1.0)).sum())
