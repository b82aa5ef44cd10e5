"""The learner: a policy network plus how its outputs map to actions, losses and disagreement.

Box actions use a regression head or ``bins`` classes per dimension (the paper's 20 steering
classes, nearest bin centre); Discrete actions use a class head. The network is the built-in MLP
(vector observations) or CNN (images), or the user's (``--policy``, see ``policy_factory``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from dadagger.algorithm import rules, scoring
from dadagger.config import NetConfig, ScoringConfig
from dadagger.errors import UserError
from dadagger.learner.policies import ModulePolicy, Net, cnn, mlp
from dadagger.plugins import import_attr
from dadagger.storage.data import SOURCES


@dataclass(frozen=True)
class ActionCoding:
    """Targets, decoding and loss for one action space; ``classes == 0`` means regression, whose
    values are the raw outputs, or with ``squash`` tanh of them scaled to the Box bounds."""

    space: gym.spaces.Box | gym.spaces.Discrete
    classes: int
    squash: bool = False

    @classmethod
    def for_space(
        cls, space: gym.spaces.Space, head: str, bins: int, output: str = "linear"
    ) -> ActionCoding:
        if isinstance(space, gym.spaces.Discrete):
            if head == "regression":
                raise UserError("--head regression: a Discrete action space needs a class head")
            return cls(space, int(space.n))
        if isinstance(space, gym.spaces.Box):
            if head != "classification":
                bounded = np.isfinite(space.low).all() and np.isfinite(space.high).all()
                if output == "tanh" and not bounded:
                    raise UserError("--output tanh needs finite Box bounds")
                return cls(space, 0, squash=output == "tanh")
            if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()) or bins < 2:
                raise UserError("--head classification needs finite Box bounds and --bins >= 2")
            return cls(space, bins)
        raise UserError(
            f"unsupported action space {space}: dadagger supports Box and Discrete actions"
        )

    @property
    def dims(self) -> int:
        return 1 if isinstance(self.space, gym.spaces.Discrete) else int(np.prod(self.space.shape))

    @property
    def out_dim(self) -> int:
        return self.dims * max(self.classes, 1)

    @property
    def action_shape(self) -> tuple[int, ...]:
        return () if isinstance(self.space, gym.spaces.Discrete) else tuple(self.space.shape)

    @property
    def box(self) -> gym.spaces.Box:
        """The space, where the coding needs its bounds (regression, bins)."""
        if not isinstance(self.space, gym.spaces.Box):
            raise TypeError(f"expected a Box action space, got {self.space}")
        return self.space

    def _bin_centres(self) -> tuple[np.ndarray, np.ndarray]:
        low, high = self.box.low.reshape(-1), self.box.high.reshape(-1)
        return low, (high - low) / (self.classes - 1)

    def targets(self, actions: np.ndarray) -> torch.Tensor:
        """Expert actions ``(N, *action_shape)`` -> float ``(N, D)`` or class indices ``(N, D)``."""
        flat = np.asarray(actions).reshape(len(actions), self.dims)
        if self.classes == 0:
            return torch.as_tensor(flat, dtype=torch.float32)
        if isinstance(self.space, gym.spaces.Discrete):
            return torch.as_tensor(flat - self.space.start, dtype=torch.long)
        low, step = self._bin_centres()
        idx = np.rint((np.clip(flat, low, self.space.high.reshape(-1)) - low) / step)
        return torch.as_tensor(idx, dtype=torch.long)

    def split(self, outputs: torch.Tensor) -> torch.Tensor:
        """Raw outputs ``(G, N, out)`` -> values ``(G, N, D)`` or logits ``(G, N, D, K)``."""
        if self.classes:
            return outputs.reshape(*outputs.shape[:2], self.dims, self.classes)
        if not self.squash:
            return outputs
        low, high = (
            torch.as_tensor(b.reshape(-1), dtype=outputs.dtype, device=outputs.device)
            for b in (self.box.low, self.box.high)
        )
        return low + (torch.tanh(outputs) + 1) * (0.5 * (high - low))

    def loss(
        self,
        outputs: torch.Tensor,
        targets: torch.Tensor,
        class_weights: torch.Tensor | None,
        sample_weights: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Summed over members, averaged over samples and action dims; ``sample_weights (G, N)``
        (a bootstrap ensemble's resample counts) weight each member's samples."""
        pred = self.split(outputs)
        if self.classes == 0:
            err = F.mse_loss(pred, targets.expand_as(pred), reduction="none")  # (G, N, D)
            if sample_weights is None:
                return err.mean(dim=(1, 2)).sum()
            return (err.mean(dim=2) * sample_weights).mean(dim=1).sum()
        g, n, d, k = pred.shape
        flat_t = targets.unsqueeze(0).expand(g, n, d).reshape(-1)
        ce = F.cross_entropy(pred.reshape(-1, k), flat_t, weight=class_weights, reduction="none")
        if sample_weights is None:
            return ce.reshape(g, n * d).mean(dim=1).sum()
        return (ce.reshape(g, n, d).mean(dim=2) * sample_weights).mean(dim=1).sum()

    def actions(self, outputs: torch.Tensor) -> np.ndarray:
        """Average over G (values, or class probabilities) and decode to env actions."""
        pred = self.split(outputs)
        if self.classes == 0:
            flat = (pred[0] if len(pred) == 1 else pred.mean(dim=0)).cpu().numpy()
            # np.clip's own overhead is several times this at a roll-out step's batch size
            low, high = self.box.low, self.box.high
            return np.minimum(np.maximum(flat.reshape(-1, *low.shape), low), high)
        idx = pred.softmax(dim=-1).mean(dim=0).argmax(dim=-1).cpu().numpy()  # (N, D)
        if isinstance(self.space, gym.spaces.Discrete):
            return idx[:, 0] + self.space.start
        low, step = self._bin_centres()
        return (low + idx * step).astype(self.space.dtype).reshape(-1, *self.action_shape)

    def wrong(
        self, actions: np.ndarray, expert_actions: np.ndarray, tolerance: float
    ) -> np.ndarray:
        """``(N,)`` bool: the learner's action is another class than the expert's (Discrete), or
        further from it than ``tolerance`` of the action range in some dimension (Box; where a
        bound is infinite, ``tolerance`` in the action's own units)."""
        if isinstance(self.space, gym.spaces.Discrete):
            return np.asarray(actions).reshape(-1) != np.asarray(expert_actions).reshape(-1)
        return np.asarray((self._scaled_gap(actions, expert_actions) > tolerance).any(axis=1))

    def error(self, actions: np.ndarray, expert_actions: np.ndarray) -> np.ndarray:
        """``(N,)`` the learner's action error: 1 for another class than the expert's (Discrete),
        else the Euclidean distance to the expert's action in units of the action range (Box;
        where a bound is infinite, in the action's own units)."""
        if isinstance(self.space, gym.spaces.Discrete):
            return self.wrong(actions, expert_actions, 0.0).astype(np.float64)
        return np.linalg.norm(self._scaled_gap(actions, expert_actions), axis=1)

    def _scaled_gap(self, actions: np.ndarray, expert_actions: np.ndarray) -> np.ndarray:
        assert isinstance(self.space, gym.spaces.Box)  # Discrete actions compare as classes
        width = (self.space.high - self.space.low).reshape(-1)
        width = np.where(np.isfinite(width), width, 1.0)
        gap = np.abs(
            np.asarray(actions, np.float64).reshape(len(actions), -1)
            - np.asarray(expert_actions, np.float64).reshape(len(actions), -1)
        )
        return gap / width

    def disagreement(self, outputs: torch.Tensor, rule: str) -> torch.Tensor:
        pred = self.split(outputs)
        if self.classes == 0:
            return scoring.variance(pred)
        if rule == "variance":
            return scoring.vote_variance(pred)
        return scoring.vote_entropy(pred)


def resolve_device(name: str) -> torch.device:
    """``auto``: CUDA if present, else Apple's MPS, else the CPU; a named device must exist."""
    mps = getattr(torch.backends, "mps", None)
    available = {
        "cpu": True,
        "cuda": torch.cuda.is_available(),
        "mps": bool(mps and mps.is_available()),
    }
    if name == "auto":
        name = next(d for d in ("cuda", "mps", "cpu") if available[d])
    elif not available.get(name, False):
        raise UserError(
            f"--device {name}: no such device on this machine (torch sees: "
            f"{', '.join(d for d, ok in available.items() if ok)})"
        )
    if name == "cuda":  # a run should be a function of its config: no autotuned, racy kernels
        torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = True, False
    return torch.device(name)


def policy_factory(spec: str) -> Callable[..., nn.Module]:
    """The user's network factory named by ``--policy`` (``package.module:attr`` or
    ``path/file.py:attr``): called as ``factory(obs_space, action_space, out_dim, cfg,
    **cfg.policy_kwargs)`` once per ensemble member (``cfg``: the run's ``NetConfig``), it returns
    a ``torch.nn.Module`` that maps a preprocessed batch ``(B, ...)`` to ``(B, out_dim)``
    (``ModulePolicy`` makes it a policy)."""
    factory = import_attr(spec, "--policy")
    if not callable(factory):
        raise UserError(
            f"--policy {spec!r}: not callable ({type(factory).__name__}); it must be a factory, a "
            "function or class called as factory(obs_space, action_space, out_dim, cfg) that "
            "returns a torch module"
        )
    return factory


class Learner:
    """A policy with its action coding; builds fresh networks from ``cfg`` (for scratch fits),
    and scores states as ``scoring_cfg`` says.

    ``fitted`` says whether ``net`` has been trained (or loaded) yet: a warm-started fit needs
    something to start from. ``bootstrap``: each member is fitted on its own resample of the
    dataset. The net lives on ``device``; observations in, and actions and scores out, are numpy
    arrays on the CPU.
    """

    def __init__(
        self,
        cfg: NetConfig,
        scoring_cfg: ScoringConfig,
        obs_space: gym.spaces.Space,
        action_space: gym.spaces.Space,
    ) -> None:
        if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) not in (1, 3):
            raise UserError(
                f"unsupported observation space {obs_space}: need a Box of shape (D,) or (H, W, C)"
            )
        if (
            scoring_cfg.disagreement == "variance"
            and cfg.head == "auto"
            and isinstance(action_space, gym.spaces.Discrete)
        ):
            raise UserError("--disagreement variance: Discrete actions are unordered; use entropy")
        self.cfg, self.obs_space = cfg, obs_space
        self.coding = ActionCoding.for_space(action_space, cfg.head, cfg.bins, cfg.output)
        self.rule = scoring_cfg.disagreement
        self.samples = scoring_cfg.members  # scored predictions per state
        self.members = scoring_cfg.members if scoring_cfg.uncertainty != "dropout" else 1
        self.bootstrap = scoring_cfg.uncertainty == "bootstrap"
        self.device = resolve_device(cfg.device)
        self.factory = None if cfg.policy is None else policy_factory(cfg.policy)
        self.net: Net = self.new_net()
        self.fitted = False

    def new_net(self) -> Net:
        c = self.cfg
        if self.factory is not None:
            image = len(self.obs_space.shape) == 3
            nets = [self._user_net(self.factory) for _ in range(self.members)]
            return ModulePolicy(
                nets,
                obs_shape=tuple(self.obs_space.shape),
                image=image,
                out_dim=self.coding.out_dim,
                spec=str(c.policy),
            ).to(self.device)
        if len(self.obs_space.shape) == 3:
            if min(self.obs_space.shape[:2]) < 2 ** (len(c.cnn_channels) + 1):
                raise UserError(
                    f"cnn_channels: {len(c.cnn_channels)} stride-2 convolutions need "
                    f"images larger than {self.obs_space.shape}"
                )
            net = cnn(
                obs_shape=self.obs_space.shape,
                out_dim=self.coding.out_dim,
                hidden=c.widths(image=True),
                members=self.members,
                dropout=c.dropout,
                channels=c.cnn_channels,
            )
        else:
            net = mlp(
                obs_dim=self.obs_space.shape[0],
                out_dim=self.coding.out_dim,
                hidden=c.widths(image=False),
                members=self.members,
                dropout=c.dropout,
                activation=c.activation,
            )
        return net.to(self.device)  # initialised from the CPU generator whatever the device

    def _user_net(self, factory: Callable[..., nn.Module]) -> nn.Module:
        """One member from the user's factory (its own init, from torch's generator), handed
        the network config with ``hidden`` resolved."""
        c = self.cfg
        image = len(self.obs_space.shape) == 3
        resolved = replace(c, hidden=c.widths(image))
        args = (self.obs_space, self.coding.space, self.coding.out_dim, resolved)
        try:
            inspect.signature(factory).bind(*args, **c.policy_kwargs)
        except TypeError as exc:
            kwargs = ", **policy_kwargs" if c.policy_kwargs else ""
            raise UserError(
                f"--policy {c.policy!r}: cannot be called as factory(obs_space, action_space, "
                f"out_dim, cfg{kwargs}): {exc}"
            ) from None
        except ValueError:  # no signature to check (a builtin): the call will say
            pass
        net = factory(*args, **c.policy_kwargs)
        if not isinstance(net, nn.Module):
            raise UserError(
                f"--policy {c.policy!r}: returned a {type(net).__name__}, not a torch.nn.Module"
            )
        return net

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """``mean``: dropout off, members averaged; ``sample``: one dropout mask, or member 0."""
        x = torch.as_tensor(obs).to(self.device)
        if self.cfg.act == "mean":
            self.net.set_dropout(False)
            return self.coding.actions(self.net(x))
        self.net.set_dropout(True)
        out = self.net(x)[:1] if self.members > 1 else self.net.sample(x, 1)
        return self.coding.actions(out)

    @torch.inference_mode()
    def mean_actions(self, obs: np.ndarray) -> np.ndarray:
        """The actions of ``act: mean``: dropout off, members averaged."""
        self.net.set_dropout(False)
        chunks = (
            torch.as_tensor(obs[i : i + 4096]).to(self.device) for i in range(0, len(obs), 4096)
        )
        parts = [self.coding.actions(self.net(x)) for x in chunks]
        return np.concatenate(parts) if parts else np.zeros((0, *self.coding.action_shape))

    def errors(self, obs: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """``(N,)`` the action error (``ActionCoding.error``) of this learner's ``mean_actions``
        against the expert's ``labels``."""
        return self.coding.error(self.mean_actions(obs), labels) if len(obs) else np.zeros(0)

    @torch.inference_mode()
    def scores(self, obs: np.ndarray) -> np.ndarray:
        """Disagreement per state ``(N,)`` from M dropout masks (dropout ON) or M members."""
        self.net.set_dropout(self.members == 1)
        chunk = max(1, 8192 // self.samples)  # M x chunk rows stay in cache: ~1.3x faster
        parts = []
        for start in range(0, len(obs), chunk):
            x = torch.as_tensor(obs[start : start + chunk]).to(self.device)
            out = self.net(x) if self.members > 1 else self.net.sample(x, self.samples)
            parts.append(self.coding.disagreement(out, self.rule))
        return torch.cat(parts).cpu().numpy().astype(np.float64) if parts else np.zeros(0)

    @torch.inference_mode()
    def features(self, obs: np.ndarray) -> np.ndarray:
        """States in the learner's feature space ``(N, F)`` (``Policy.embed``,
        ``ModulePolicy.embed``), for the rules that measure spread or novelty."""
        self.net.set_dropout(False)
        parts = [
            self.net.embed(torch.as_tensor(obs[start : start + 4096]).to(self.device))
            .flatten(1)
            .cpu()
            for start in range(0, len(obs), 4096)
        ]
        return torch.cat(parts).numpy().astype(np.float64) if parts else np.zeros((0, 0))


class PastLearners:
    """The learners of earlier iterations, for the rules that look at what they did: iteration
    j's weights (``weights(j)``) loaded into a scratch learner made by ``make``. The loop and the
    replay screen both ask here, so their rules see the same numbers.

    ``errors_before`` (``rules.Context.past_errors``): for each iteration j >= 1, the states
    queried in j and the error on them of the learner that drove j's roll-out, measured before it
    learnt their labels (iteration j-1's weights); each iteration's computed once.
    ``change`` (``rules.Context.action_change``): how far the learner's last fit moved its
    action on each state."""

    def __init__(
        self, make: Callable[[], Learner], weights: Callable[[int], dict[str, torch.Tensor]]
    ) -> None:
        self._make, self._weights = make, weights
        self._scratch: Learner | None = None
        self._errors: dict[int, np.ndarray] = {}

    def errors_before(
        self, i: int, store: Any, features: Callable[[np.ndarray], np.ndarray]
    ) -> rules.PastErrors:
        """``rules.PastErrors`` of the queried rows of ``store`` from iterations 1..i-1, their
        states in the feature space of ``features`` (the current learner's)."""
        iteration, source = np.asarray(store["iteration"]), np.asarray(store["source"])
        rows = np.flatnonzero((iteration >= 1) & (iteration < i) & (source == SOURCES["queried"]))
        if not len(rows):
            return rules.PastErrors(np.zeros((0, 0)), np.zeros(0), np.zeros(0, int))
        obs, labels = store.columns["obs"].take(rows), store.columns["action"].take(rows)
        errors = np.empty(len(rows))
        for j in np.unique(iteration[rows]):
            mine = iteration[rows] == j
            if j not in self._errors:
                self._errors[j] = self._learner_of(j - 1).errors(obs[mine], labels[mine])
            errors[mine] = self._errors[j]
        return rules.PastErrors(features(obs), errors, iteration[rows].astype(int))

    def change(self, i: int, obs: np.ndarray, current: Learner) -> np.ndarray:
        """``(N,)`` on iteration i's states ``obs``: the distance (``ActionCoding.error``) between
        the action of ``current``, the learner that drove (iteration i-1's), and that of the one
        before it (i-2's), both dropout off; empty at iteration 1, which has no learner before."""
        if i < 2:
            return np.zeros(0)
        return current.errors(obs, self._learner_of(i - 2).mean_actions(obs))

    def _learner_of(self, iteration: int) -> Learner:
        with torch.random.fork_rng(devices=[]):  # a new net's init draws: the run's stay its own
            if self._scratch is None:
                self._scratch = self._make()
            self._scratch.net.load_state_dict(self._weights(iteration))
        return self._scratch
