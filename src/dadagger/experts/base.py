"""The expert protocol: anything that labels a batch of expert inputs with actions.

An expert reads either the observations (``uses_privileged = False``) or the privileged record
that the environment puts in ``info["expert_input"]`` at every step (``uses_privileged = True``),
which the rollout stores beside each observation so the expert can label later, offline.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Expert(Protocol):
    """``expert(inputs)`` maps inputs of shape ``(N, *input_shape)`` to actions
    ``(N, *action_shape)``."""

    @property
    def uses_privileged(self) -> bool: ...  # read-only: a plain attribute satisfies it too

    def __call__(self, inputs: np.ndarray) -> np.ndarray: ...


class FunctionExpert:
    """Wrap a plain function of ONE observation (or one privileged record) returning one action."""

    def __init__(
        self, fn: Callable[[np.ndarray], object], *, uses_privileged: bool = False
    ) -> None:
        self.fn = fn
        self.uses_privileged = uses_privileged

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        return np.stack([np.asarray(self.fn(x)) for x in inputs]) if len(inputs) else np.empty((0,))
