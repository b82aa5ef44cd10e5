"""Learner networks (nn.Modules only): an MLP and a CNN, each a single net or an M-member ensemble,
and ``ModulePolicy``, a user's network (``--policy``) made one.

Every layer of the built-in nets works on tensors shaped ``(G, B, ...)``: G is the number of
ensemble members, or of dropout samples of one net (weights of shape ``(1, ...)`` broadcast over
G), so M dropout masks or M members are one batched pass, never M calls.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, TypeAlias

import torch
import torch.nn.functional as F
from torch import nn

from dadagger.errors import UserError


class EnsembleLinear(nn.Module):
    """``(G, B, in) -> (G, B, out)`` with one weight matrix per member (G == members, or
    members == 1)."""

    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features))
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's default init, drawn per member
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.weight.shape[0] == 1:  # one net, G copies (dropout samples): a single GEMM
            y = torch.addmm(self.bias[0], x.reshape(-1, x.shape[-1]), self.weight[0])
            return y.reshape(*x.shape[:-1], y.shape[-1])
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleConv2d(nn.Module):
    """``(G, B, C, H, W) -> (G, B, C', H', W')``: a grouped convolution when G == members > 1."""

    def __init__(self, members: int, in_ch: int, out_ch: int, kernel: int, stride: int) -> None:
        super().__init__()
        self.members, self.stride = members, stride
        convs = [nn.Conv2d(in_ch, out_ch, kernel, stride) for _ in range(members)]
        self.weight = nn.Parameter(torch.cat([c.weight.detach() for c in convs]))
        # every conv has a bias (bias=True is Conv2d's default); the filter only narrows the type
        self.bias = nn.Parameter(torch.cat([c.bias.detach() for c in convs if c.bias is not None]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        g, b, c, h, w = x.shape
        if self.members == 1:
            y = F.conv2d(x.reshape(g * b, c, h, w), self.weight, self.bias, self.stride)
            return y.reshape(g, b, *y.shape[1:])
        y = F.conv2d(
            x.transpose(0, 1).reshape(b, g * c, h, w),
            self.weight,
            self.bias,
            self.stride,
            groups=self.members,
        )
        return y.reshape(b, g, -1, *y.shape[2:]).transpose(0, 1)


class Flatten(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.flatten(2)


class Policy(nn.Module):
    """``layers`` on ``(G, B, ...)``; ``forward(obs)`` returns raw outputs ``(members, B, out)``.

    Examples:
        >>> net = mlp(obs_dim=3, out_dim=2, hidden=[8], members=4, dropout=0.1)
        >>> net(torch.zeros(5, 3)).shape
        torch.Size([4, 5, 2])
    """

    obs_mean: torch.Tensor  # buffers (registered in __init__; the fit sets them)
    obs_std: torch.Tensor

    def __init__(
        self, layers: list[nn.Module], *, members: int, obs_shape: tuple[int, ...], image: bool
    ) -> None:
        super().__init__()
        self.layers = nn.Sequential(*layers)
        # dropout is the identity in eval mode, but its module calls are not free at roll-out batch
        # sizes; a tuple is not registered, so state_dict is unchanged
        self._eval_layers = tuple(m for m in layers if not isinstance(m, nn.Dropout))
        self.members, self.image = members, image
        self._flat: tuple | None = None
        self._flat_norm: tuple[torch.Tensor, torch.Tensor] = (torch.zeros(0), torch.ones(0))
        self.register_buffer("obs_mean", torch.zeros(obs_shape))
        self.register_buffer("obs_std", torch.ones(obs_shape))

    def preprocess(self, obs: torch.Tensor) -> torch.Tensor:
        return preprocess(obs, self.image, self.obs_mean, self.obs_std)

    def set_dropout(self, on: bool) -> None:
        """Dropout on (acting by a sample, scoring) or off (acting by the mean, features); the
        fit sets train and eval mode itself. Here dropout is the only thing train mode changes."""
        if self.training != on:  # train() walks every module: skip it when already so
            self.train(on)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.training and self.members == 1 and not self.image:
            return self._forward_flat(obs)
        x = self.preprocess(obs)
        x = x.unsqueeze(0).expand(self.members, *x.shape)
        if self.training:
            return self.layers(x)
        for layer in self._eval_layers:
            x = layer(x)
        return x

    def _forward_flat(self, obs: torch.Tensor) -> torch.Tensor:
        """A single vector net with dropout off, as a roll-out calls it once per step: at batch
        sizes of a few states the module calls and parameter look-ups, not the arithmetic, are
        the cost. The same kernels on the same numbers as the layers (addmm on ``(B, F)``), from
        views of the parameters taken once per switch to eval mode (optimisers and
        ``load_state_dict`` update those tensors in place)."""
        if self._flat is None:
            with torch.no_grad():
                self._flat = tuple(
                    (layer.bias.detach()[0], layer.weight.detach()[0])
                    if isinstance(layer, EnsembleLinear)
                    else layer.forward
                    for layer in self._eval_layers
                )
                self._flat_norm = (self.obs_mean.detach(), self.obs_std.detach())
        mean, std = self._flat_norm
        x = (obs.float() - mean) / std
        for step in self._flat:
            x = torch.addmm(step[0], x, step[1]) if isinstance(step, tuple) else step(x)
        return x.unsqueeze(0)

    def train(self, mode: bool = True) -> Policy:
        self._flat = None  # rebuilt on the next eval-mode forward
        return super().train(mode)

    def _apply(self, fn, recurse=True):  # .to(), .float(), ...: the tensors may be new ones
        self._flat = None
        return super()._apply(fn, recurse)

    def __getstate__(self) -> dict:  # a copy must not share the original's parameter views
        return {**self.__dict__, "_flat": None}

    def sample(self, obs: torch.Tensor, samples: int) -> torch.Tensor:
        """``samples`` dropout-on outputs of a single net ``(samples, B, out)``, in one pass.

        The layers before the first dropout are deterministic, so they run once per state and
        only the rest runs on ``samples`` copies.
        """
        if self.members != 1:
            raise ValueError(
                "sample() draws dropout masks of a single net; use forward() for ensembles"
            )
        layers = list(self.layers)
        first = next((i for i, m in enumerate(layers) if isinstance(m, nn.Dropout)), len(layers))
        x = self.preprocess(obs).unsqueeze(0)
        for layer in layers[:first]:
            x = layer(x)
        x = x.expand(samples, *x.shape[1:])
        for layer in layers[first:]:
            x = layer(x)
        return x

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """``(B, F)``: the input of the output layer with dropout off, averaged over members (for
        images); standardised observations for vectors, whose own space is the better metric."""
        x = self.preprocess(obs)
        if not self.image:
            return x
        x = x.unsqueeze(0).expand(self.members, *x.shape)
        for layer in self._eval_layers[:-1]:
            x = layer(x)
        return x.mean(dim=0)


def preprocess(
    obs: torch.Tensor, image: bool, mean: torch.Tensor, std: torch.Tensor
) -> torch.Tensor:
    """What a network sees: images HWC uint8 -> CHW float in [0, 1]; vectors standardised by
    the fit's statistics (``mean``, ``std``: zeros and ones until a fit sets them)."""
    if image:
        return obs.float().div(255.0).permute(0, 3, 1, 2)
    return (obs.float() - mean) / std


def mlp(
    *,
    obs_dim: int,
    out_dim: int,
    hidden: list[int],
    members: int = 1,
    dropout: float = 0.0,
    activation: str = "tanh",
) -> Policy:
    """The paper's Half Cheetah learner for hidden=[256, 128]: Linear-act-dropout per hidden
    layer."""
    act = {"tanh": nn.Tanh, "relu": nn.ReLU}[activation]
    layers: list[nn.Module] = []
    width = obs_dim
    for h in hidden:
        layers += [EnsembleLinear(members, width, h), act(), nn.Dropout(dropout)]
        width = h
    layers.append(EnsembleLinear(members, width, out_dim))
    return Policy(layers, members=members, obs_shape=(obs_dim,), image=False)


def cnn(
    *,
    obs_shape: tuple[int, int, int],
    out_dim: int,
    hidden: list[int],
    members: int = 1,
    dropout: float = 0.0,
    channels: Sequence[int] = (24, 36, 48, 64),
) -> Policy:
    """The paper's Car Racing learner: 4x4 stride-2 convolutions, dropout only in the FC head."""
    h, w, c = obs_shape
    layers: list[nn.Module] = []
    for out_ch in channels:
        layers += [EnsembleConv2d(members, c, out_ch, 4, 2), nn.ReLU()]
        c, h, w = out_ch, (h - 4) // 2 + 1, (w - 4) // 2 + 1
        if min(h, w) < 1:
            raise ValueError(
                f"observation {obs_shape} is too small for {len(channels)} convolutions"
            )
    layers.append(Flatten())
    width = c * h * w
    for units in hidden:
        layers += [nn.Dropout(dropout), EnsembleLinear(members, width, units), nn.ReLU()]
        width = units
    layers += [nn.Dropout(dropout), EnsembleLinear(members, width, out_dim)]
    return Policy(layers, members=members, obs_shape=tuple(obs_shape), image=True)


DROPOUT_MODULES = (
    nn.Dropout,
    nn.Dropout1d,
    nn.Dropout2d,
    nn.Dropout3d,
    nn.AlphaDropout,
    nn.FeatureAlphaDropout,
)
EVAL_ROWS = 256  # rows per pass of a user's network in eval mode (memory stays bounded)


class ModulePolicy(nn.Module):
    """A user's networks as a ``Policy``: ``nets`` are the members (one for dropout scoring),
    each mapping a preprocessed batch ``(B, ...)`` (see ``preprocess``) to ``(B, out_dim)``;
    ``forward(obs)`` stacks them to ``(members, B, out_dim)``.

    Modes: ``train()`` puts every module in train mode (the fit's); ``eval()`` every module in
    eval mode; ``set_dropout(True)`` eval mode but for the ``nn.Dropout*`` modules, so that
    dropout samples and acting by a sample never use or change batch statistics (BatchNorm keeps
    its running ones). In eval mode and with dropout on the rows are passed ``EVAL_ROWS`` at a
    time: every row's output is its own there.

    Examples:
        >>> nets = [nn.Sequential(nn.Linear(3, 8), nn.Dropout(0.1), nn.Linear(8, 2))]
        >>> policy = ModulePolicy(nets, obs_shape=(3,), image=False, out_dim=2)
        >>> policy(torch.zeros(5, 3)).shape
        torch.Size([1, 5, 2])
        >>> policy.set_dropout(True)
        >>> policy.sample(torch.zeros(5, 3), 4).shape
        torch.Size([4, 5, 2])
    """

    obs_mean: torch.Tensor  # buffers (registered in __init__; the fit sets them)
    obs_std: torch.Tensor

    def __init__(
        self,
        nets: Sequence[nn.Module],
        *,
        obs_shape: tuple[int, ...],
        image: bool,
        out_dim: int,
        spec: str = "",
    ) -> None:
        super().__init__()
        self.register_buffer("obs_mean", torch.zeros(obs_shape))
        self.register_buffer("obs_std", torch.ones(obs_shape))
        self.nets = nn.ModuleList(nets)
        self.members, self.image, self.out_dim, self.spec = len(nets), image, out_dim, spec
        self._dropouts = [m for m in self.nets.modules() if isinstance(m, DROPOUT_MODULES)]
        self._state = "train"  # train, eval or dropout

    @property
    def has_dropout(self) -> bool:
        """Whether dropout samples differ: some ``nn.Dropout*`` module has ``p > 0``."""
        return any(m.p > 0 for m in self._dropouts)

    def preprocess(self, obs: torch.Tensor) -> torch.Tensor:
        """``preprocess``, images made contiguous ``(B, C, H, W)``: what torchvision's models
        and ``x.view`` expect (the permuted view is channels-last in memory, and oneDNN's 1x1
        stride-2 convolution backward corrupts the heap on channels-last input of under 8
        channels on AVX2 CPUs: uxlfoundation/oneDNN#6035, torch 2.13)."""
        x = preprocess(obs, self.image, self.obs_mean, self.obs_std)
        return x.contiguous() if self.image else x

    def train(self, mode: bool = True) -> ModulePolicy:
        self._state = "train" if mode else "eval"
        return super().train(mode)

    def set_dropout(self, on: bool) -> None:
        """Dropout on (every other module in eval mode) or everything in eval mode."""
        if self._state == ("dropout" if on else "eval"):
            return
        self.eval()
        for m in self._dropouts if on else ():
            m.train()
        self._state = "dropout" if on else "eval"

    def _pass(self, net: nn.Module, x: torch.Tensor) -> torch.Tensor:
        if self.training or len(x) <= EVAL_ROWS:
            y = net(x)
        else:
            y = torch.cat([net(x[i : i + EVAL_ROWS]) for i in range(0, len(x), EVAL_ROWS)])
        if not isinstance(y, torch.Tensor) or y.shape != (len(x), self.out_dim):
            got = tuple(y.shape) if isinstance(y, torch.Tensor) else type(y).__name__
            raise UserError(
                f"--policy {self.spec!r}: the network returned {got} for a batch of {len(x)}; "
                f"it must return (B, out_dim) = ({len(x)}, {self.out_dim})"
            )
        return y

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.preprocess(obs)
        return torch.stack([self._pass(net, x) for net in self.nets])

    def sample(self, obs: torch.Tensor, samples: int) -> torch.Tensor:
        """``samples`` outputs of a single net ``(samples, B, out)``, each row with its own
        dropout masks (as the modules' modes stand: ``set_dropout(True)`` first): passes of
        ``samples`` copies of ``EVAL_ROWS // samples`` states, so that a pass holds
        ``EVAL_ROWS`` rows whatever ``samples``."""
        if self.members != 1:
            raise ValueError(
                "sample() draws dropout masks of a single net; use forward() for ensembles"
            )
        x, block, parts = self.preprocess(obs), max(1, EVAL_ROWS // samples), []
        for i in range(0, len(x), block):
            part = x[i : i + block]
            copies = part.unsqueeze(0).expand(samples, *part.shape).flatten(0, 1)
            parts.append(self._pass(self.nets[0], copies).reshape(samples, len(part), -1))
        return torch.cat(parts, dim=1) if parts else x.new_zeros(samples, 0, self.out_dim)

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """``(B, ...)``: the members' own ``embed(x)`` of the preprocessed batch, averaged over
        members, where the network has that method; else the preprocessed batch itself."""
        x = self.preprocess(obs)
        embeds: list[Any] = [getattr(net, "embed", None) for net in self.nets]
        if not all(callable(embed) for embed in embeds):
            return x
        return torch.stack(
            [
                torch.cat([embed(x[i : i + EVAL_ROWS]) for i in range(0, len(x), EVAL_ROWS)])
                for embed in embeds
            ]
        ).mean(dim=0)


Net: TypeAlias = Policy | ModulePolicy
"""What ``Learner.net`` is: a built-in network or a user's."""
