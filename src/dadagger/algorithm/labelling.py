"""Who answers the loop's queries: the expert (in a child process, killed if it hangs), or with
``--expert remote`` a person labelling in ``dadagger serve``, whose answers the loop waits for.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dadagger.algorithm.rollout import Episodes
from dadagger.config import ExpertConfig
from dadagger.experts import CheckedExpert, load_expert, open_expert
from dadagger.experts.base import Expert
from dadagger.interfaces.remote.expert import RemoteExpert, is_remote


def start(cfg: ExpertConfig, *, threads: int, opened: ExitStack) -> Expert | None:
    """What must come before the run's envs are made: the expert's process, started (it loads
    meanwhile; torch ``threads`` in it), or for a person with ``remote:SPEC`` the expert SPEC,
    loaded and never called (for its env and inputs). Its module, imported here, may register
    the env. Returns that expert (None: plain ``remote``); what must be stopped goes on
    ``opened``."""
    if is_remote(cfg.expert):
        spec = cfg.expert.removeprefix("remote:")
        return None if cfg.expert == "remote" else load_expert(spec, trust_pickle=cfg.trust_pickle)
    expert = open_expert(
        cfg.expert, timeout=cfg.expert_timeout, threads=threads, trust_pickle=cfg.trust_pickle
    )
    if hasattr(expert, "close"):
        opened.callback(expert.close)
    return expert


class Labeller:
    """Asks about states and checks every answer (``expert``: a ``CheckedExpert``); for a person
    (``remote``), it first shows them the states in context, and keeps the seconds each label
    took."""

    def __init__(self, expert: CheckedExpert, remote: RemoteExpert | None = None) -> None:
        self.expert, self.remote = expert, remote
        self.uses_privileged = expert.uses_privileged

    @classmethod
    def open(
        cls,
        cfg: ExpertConfig,
        run_dir: Path,
        action_space: gym.spaces.Space,
        started: Expert | None,
        *,
        run: dict[str, Any],
        make_env: Callable[..., gym.Env],
        opened: ExitStack,
    ) -> Labeller:
        """The labeller of the run in ``run_dir``, from what :func:`start` returned; a person's
        queue is opened in the run directory, bound to the run's config ``run`` (its
        ``to_dict()``; ``make_env(**overrides)`` renders what they see)."""
        if not is_remote(cfg.expert):
            assert started is not None  # the expert start() opened
            return cls(CheckedExpert(started, action_space, spec=cfg.expert))
        remote = RemoteExpert.open(
            run_dir, action_space, run=run, template=started, make_env=make_env
        )
        opened.callback(remote.close)
        return cls(CheckedExpert(remote, action_space, spec=cfg.expert), remote)

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        """The checked answers for ``inputs`` (what the expert reads: observations, or its
        privileged records)."""
        return self.expert(inputs)

    def ask(
        self, iteration: int, eps: Episodes, picked: np.ndarray, seeds: np.ndarray
    ) -> np.ndarray:
        """The labels of the states ``picked`` of ``eps`` (rolled out from ``seeds``), in that
        order; a person sees each state with the frames around it, and is waited for."""
        if self.remote is not None:
            self.remote.describe(iteration, eps, picked, seeds)
        return self.expert(eps.expert_inputs(self.uses_privileged)[picked])

    def label_seconds(self, iteration: int, n: int) -> np.ndarray | None:
        """The seconds a person spent on each of ``iteration``'s ``n`` labels (None: no person
        labels)."""
        return None if self.remote is None else self.remote.label_seconds(iteration, n)
