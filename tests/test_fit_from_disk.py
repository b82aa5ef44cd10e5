"""A fit that reads its minibatches from the dataset's segments on disk is bitwise the fit on
in-memory arrays: the same rows, in the same order."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from dadagger.config import FitConfig
from dadagger.learner import training
from dadagger.storage.data import Column, DatasetStore
from tests.conftest import learner_of, tiny

VECTOR = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
PIXELS = gym.spaces.Box(0, 255, (8, 8, 3), np.uint8)
STEER = gym.spaces.Box(-1, 1, (2,), np.float32)


def _store(path, obs: np.ndarray, actions: np.ndarray, cuts: list[int]) -> DatasetStore:
    store = DatasetStore(path)
    for a, b in zip([0, *cuts], [*cuts, len(obs)], strict=True):
        store.append(obs=obs[a:b], action=actions[a:b], iteration=np.zeros(b - a, np.int32))
    return store


def _fit(cfg, space, obs, actions) -> tuple[tuple[float, float], dict[str, torch.Tensor]]:
    torch.manual_seed(0)
    learner = learner_of(cfg, space, STEER)
    losses = training.fit(learner, obs, actions, cfg.part(FitConfig), np.random.default_rng(7))
    return losses, learner.net.state_dict()


@pytest.mark.parametrize(
    "space, cfg",
    [
        (
            VECTOR,
            tiny(normalize_obs=True, val_fraction=0.5, batch_size=64, epochs=2),
        ),  # val in 2 chunks
        (
            PIXELS,
            tiny(
                head="classification",
                bins=5,
                hidden=[8],
                cnn_channels=[4],
                batch_size=32,
                epochs=2,
                class_weighting=True,
            ),
        ),
    ],
    ids=["mlp", "cnn"],
)
def test_a_fit_from_disk_equals_the_fit_in_memory(tmp_path, monkeypatch, space, cfg):
    rng = np.random.default_rng(1)
    n = 2200 if space is VECTOR else 300
    obs = (
        rng.normal(size=(n, 3))
        if space is VECTOR
        else rng.integers(0, 256, (n, 8, 8, 3), dtype=np.uint8)
    )
    actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    store = _store(tmp_path / "dataset", obs, actions, cuts=[n // 7, n // 7 + 1, n // 2])
    reads = []
    real_take = Column.take
    monkeypatch.setattr(
        Column, "take", lambda self, rows: reads.append(len(rows)) or real_take(self, rows)
    )

    in_memory = _fit(cfg, space, obs, actions)
    assert reads == []
    loaded_once = _fit(cfg, space, store.columns["obs"], store["action"])
    assert reads[-1] == n and len(reads) == 2  # store["action"], then obs read whole, once
    monkeypatch.setattr(training, "MEMORY_BUDGET_BYTES", obs.nbytes - 1)
    from_disk = _fit(cfg, space, store.columns["obs"], store["action"])
    n_train = n - round(cfg.val_fraction * n)
    assert (
        len(reads[3:]) > n_train // cfg.batch_size and max(reads[3:]) < n
    )  # batch by batch, never whole

    for other in (loaded_once, from_disk):
        assert other[0] == in_memory[0]
        assert other[1].keys() == in_memory[1].keys()
        assert all(torch.equal(other[1][k], in_memory[1][k]) for k in in_memory[1])
