"""Shared fixtures: tiny configurations that run in a second or two."""

from __future__ import annotations

import numpy as np
import pytest

from dadagger import RunConfig


def tiny(**changes) -> RunConfig:
    base = {
        "env": "dadagger/PointMass-v0",
        "expert": "point-mass",
        "iterations": 2,
        "initial_episodes": 1,
        "rollout_episodes": 2,
        "eval_episodes": 2,
        "num_envs": 2,
        "epochs": 3,
        "hidden": [16, 16],
        "members": 5,
        "alpha": 0.2,
    }
    return RunConfig(**(base | changes))


class SpyExpert:
    """Records every batch it is asked to label; labels like the point-mass expert."""

    uses_privileged = False

    def __init__(self) -> None:
        self.batches: list[np.ndarray] = []

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        self.batches.append(np.array(inputs))
        return np.clip(-2.5 * inputs, -1, 1)


@pytest.fixture
def spy(monkeypatch):
    """Replace expert loading so the loop's expert is a SpyExpert (returned)."""
    expert = SpyExpert()
    monkeypatch.setattr("dadagger.loop.open_expert", lambda spec, **_: expert)
    return expert
