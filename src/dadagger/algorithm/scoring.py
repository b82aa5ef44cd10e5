"""Disagreement of M predictions per state: pure functions of the predictions.

Continuous outputs: variance over the M predictions, summed over action dimensions. Classes:
entropy of the M votes (argmax per prediction), summed over action dimensions; or, for ordered
classes such as steering bins, the variance of the voted class indices.
"""

from __future__ import annotations

import torch


def variance(values: torch.Tensor) -> torch.Tensor:
    """``values (M, N, D)`` -> ``(N,)``: population variance over M, summed over D."""
    return values.var(dim=0, unbiased=False).sum(dim=-1)


def vote_entropy(logits: torch.Tensor) -> torch.Tensor:
    """``logits (M, N, D, K)`` -> ``(N,)``: entropy (nats) of the M argmax votes, summed over D."""
    m, _, _, k = logits.shape
    votes = logits.argmax(dim=-1)  # (M, N, D)
    counts = torch.nn.functional.one_hot(votes, k).sum(dim=0).float()  # (N, D, K)
    p = counts / m
    return -(p * torch.log(p.clamp_min(1e-12))).sum(dim=-1).sum(dim=-1)


def vote_variance(logits: torch.Tensor) -> torch.Tensor:
    """``logits (M, N, D, K)`` -> ``(N,)``: variance of the voted class index, summed over D."""
    return variance(logits.argmax(dim=-1).float())
