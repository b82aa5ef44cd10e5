"""A Stable-Baselines3 SAC actor as a plain torch module: export to a state dict, load it back.

The committed expert weights are a state dict (loadable with ``weights_only=True``), never a
pickled SB3 model, so an expert file can be read without executing code.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn


class SquashedActor(nn.Module):
    """SAC's deterministic action: ``low + (tanh(mu(relu-MLP(obs))) + 1) / 2 * (high - low)``."""

    low: torch.Tensor  # buffers (registered in __init__)
    high: torch.Tensor

    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = obs_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.latent = nn.Sequential(*layers)
        self.mu = nn.Linear(width, action_dim)
        self.register_buffer("low", -torch.ones(action_dim))
        self.register_buffer("high", torch.ones(action_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        squashed = torch.tanh(self.mu(self.latent(obs)))
        return self.low + (squashed + 1.0) * 0.5 * (self.high - self.low)


def export_sb3_actor(model, path: Path) -> None:
    """Write the deterministic actor of an SB3 SAC/TD3-style ``model`` as a state dict."""
    sb3_actor = model.actor
    linears = [m for m in sb3_actor.latent_pi if isinstance(m, nn.Linear)]
    obs_dim, action_dim = linears[0].in_features, sb3_actor.mu.out_features
    actor = SquashedActor(obs_dim, action_dim, tuple(m.out_features for m in linears))
    own_linears = [m for m in actor.latent if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for mine, theirs in zip(own_linears, linears, strict=True):
            mine.weight.copy_(theirs.weight)
            mine.bias.copy_(theirs.bias)
        actor.mu.weight.copy_(sb3_actor.mu.weight)
        actor.mu.bias.copy_(sb3_actor.mu.bias)
        space = model.action_space
        actor.low.copy_(torch.as_tensor(space.low, dtype=torch.float32))
        actor.high.copy_(torch.as_tensor(space.high, dtype=torch.float32))
    state = {k: v.clone() for k, v in actor.state_dict().items()}
    state["hidden"] = torch.tensor([m.out_features for m in linears])
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def load_actor(path: Path) -> SquashedActor:
    """Rebuild a :class:`SquashedActor` from a state dict written by :func:`export_sb3_actor`."""
    state = torch.load(path, map_location="cpu", weights_only=True)
    hidden = tuple(int(h) for h in state.pop("hidden"))
    obs_dim = state["latent.0.weight"].shape[1]
    action_dim = state["mu.weight"].shape[0]
    actor = SquashedActor(obs_dim, action_dim, hidden)
    actor.load_state_dict(state)
    return actor.eval()


def actor_action(actor: SquashedActor, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()


class ActorExpert:
    """An exported SAC actor as an expert (deterministic action)."""

    uses_privileged = False

    def __init__(self, actor: SquashedActor) -> None:
        self.actor = actor

    @classmethod
    def from_file(cls, path: Path) -> ActorExpert:
        from dadagger.errors import UserError

        if not Path(path).is_file():
            raise UserError(
                f"expert weights {path} not found (train them: see results/half-cheetah-expert)"
            )
        return cls(load_actor(path))

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        return actor_action(self.actor, inputs)
