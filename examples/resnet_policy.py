"""A learner network of your own: a small ResNet (torchvision's ResNet-18 in miniature: basic
residual blocks with BatchNorm, global average pooling) for image observations.

    dadagger run --env dadagger/CarRacing-v0 --env-kwargs obs_size=48 action_repeat=3 \\
        --expert car-racing-pid --policy examples/resnet_policy.py:resnet --out runs/resnet
    dadagger run ... --policy examples/resnet_policy.py:resnet --policy-kwargs width=32 blocks=[2,2]

``resnet`` is the factory ``--policy`` names: called once per ensemble member (once for dropout
scoring) with the spaces, the output width and the run's config, it returns a torch module from a
preprocessed batch, images ``(B, C, H, W)`` in [0, 1], to ``(B, out_dim)``. The dropout before
the head is what dropout scoring samples (``--dropout``, the run's rate); BatchNorm stays in eval
mode while the run scores and acts. ``embed`` is the feature space of the rules that measure
spread (kcenter, coreset): without it they would compare raw pixels. See
docs/writing-a-network.md.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import torch
from torch import nn


class Block(nn.Module):
    """ResNet's basic block: two 3x3 convolutions with BatchNorm, plus the input (projected by a
    1x1 convolution where the shape changes)."""

    def __init__(self, c_in: int, c_out: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.skip: nn.Module = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.skip = nn.Sequential(
                nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(self.bn2(self.conv2(y)) + self.skip(x))


class ResNet(nn.Module):
    """A stem (3x3 convolution, BatchNorm, ReLU), one stage of ``blocks[i]`` blocks per entry,
    each stage after the first halving the resolution and doubling the width, then global
    average pooling and a dropout-and-linear head."""

    def __init__(
        self, channels: int, out_dim: int, width: int, blocks: Sequence[int], dropout: float
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = [
            nn.Conv2d(channels, width, 3, 1, 1, bias=False),
            nn.BatchNorm2d(width),
            nn.ReLU(),
        ]
        c = width
        for stage, n in enumerate(blocks):
            out = width * 2**stage
            for k in range(n):
                layers.append(Block(c, out, 2 if stage > 0 and k == 0 else 1))
                c = out
        layers += [nn.AdaptiveAvgPool2d(1), nn.Flatten()]
        self.body = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Dropout(dropout), nn.Linear(c, out_dim))

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """The pooled features the head reads: the rules' feature space."""
        return self.body(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(x))


def resnet(
    obs_space: gym.spaces.Box,
    action_space: gym.spaces.Space,
    out_dim: int,
    cfg,
    *,
    width: int = 16,
    blocks: Sequence[int] = (1, 1),
) -> ResNet:
    """The ``--policy`` factory: images of shape ``(H, W, C)`` only (the network sees them as
    ``(B, C, H, W)``); ``width`` and ``blocks`` come from ``--policy-kwargs``."""
    if len(obs_space.shape) != 3:
        raise ValueError(f"resnet is for image observations (H, W, C), got {obs_space.shape}")
    return ResNet(obs_space.shape[-1], out_dim, width, blocks, cfg.dropout)
