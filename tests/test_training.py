"""The fit: warm starts, early stopping, bf16 autocast, and where the weights live."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from dadagger import run, training
from dadagger.learner import Learner
from tests.conftest import tiny

OBS = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
ACT = gym.spaces.Box(-1, 1, (2,), np.float32)
PIXELS = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)


def _data(n: int = 200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 3))
    return obs, np.tanh(obs[:, :2] - obs[:, 2:]).astype(np.float32)


def _weights(learner: Learner) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in learner.net.parameters()])


def _fit(learner: Learner, cfg, seed: int = 0) -> tuple[float, float]:
    obs, actions = _data()
    return training.fit(learner, obs, actions, cfg, np.random.default_rng(seed))


def _count_epochs(monkeypatch, val_losses: list[float] | None = None) -> list[int]:
    """Count the validation passes (one per epoch); optionally make them return ``val_losses``."""
    calls, real = [], training._loss

    def fake(*args):
        calls.append(1)
        return val_losses[len(calls) - 1] if val_losses else real(*args)
    monkeypatch.setattr(training, "_loss", fake)
    return calls


def test_a_first_finetune_fit_starts_fresh_whatever_the_global_rng(tmp_path):
    cfg = tiny(fit="finetune")
    torch.manual_seed(1)
    a = Learner(cfg, OBS, ACT)
    torch.manual_seed(2)  # another init at construction: the fit must not depend on it
    b = Learner(cfg, OBS, ACT)
    assert not torch.equal(_weights(a), _weights(b))
    assert _fit(a, cfg) == _fit(b, cfg)
    assert torch.equal(_weights(a), _weights(b)) and a.fitted and b.fitted


def test_finetune_starts_from_the_last_fit_and_scratch_does_not(monkeypatch):
    for fit, same in (("finetune", True), ("scratch", False)):
        cfg = tiny(fit=fit, epochs=3, finetune_epochs=1, lr=1e-12, patience=None)
        learner = Learner(cfg, OBS, ACT)
        _fit(learner, cfg)
        before = _weights(learner)
        epochs = _count_epochs(monkeypatch)
        _fit(learner, cfg, seed=1)
        assert torch.allclose(_weights(learner), before, atol=1e-6) is same
        assert len(epochs) == (1 if fit == "finetune" else 3)  # finetune_epochs only for warm fits
        monkeypatch.undo()


@pytest.mark.parametrize("patience, epochs_run", [(None, 8), (2, 4), (3, 5)])
def test_patience_stops_after_epochs_without_improvement_and_keeps_the_best(monkeypatch, patience, epochs_run):
    cfg = tiny(epochs=8, patience=patience)
    val = [1.0, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99]  # best at the second epoch
    epochs = _count_epochs(monkeypatch, val)
    learner = Learner(cfg, OBS, ACT)
    _, val_loss = _fit(learner, cfg)
    assert len(epochs) == epochs_run and val_loss == 0.5


def test_best_epoch_weights_are_restored_after_an_early_stop(monkeypatch):
    """Stopping early keeps exactly the weights a full fit keeps when the best epoch is early."""
    val = [1.0, 0.5] + [0.6 + k / 100 for k in range(6)]
    results = []
    for patience in (None, 2):
        _count_epochs(monkeypatch, val)
        cfg = tiny(epochs=8, patience=patience)
        learner = Learner(cfg, OBS, ACT)
        results.append((_fit(learner, cfg), _weights(learner)))
        monkeypatch.undo()
    assert results[0][0] == results[1][0] and torch.equal(results[0][1], results[1][1])


def test_bf16_fits_the_cnn_and_leaves_the_weights_fp32():
    cfg = tiny(precision="bf16", hidden=[8], cnn_channels=[4, 4], epochs=2, head="classification", bins=5)
    learner = Learner(cfg, PIXELS, gym.spaces.Box(-1, 1, (1,), np.float32))
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 256, (50, 16, 16, 3), dtype=np.uint8)
    train_loss, val_loss = training.fit(learner, obs, rng.uniform(-1, 1, (50, 1)).astype(np.float32), cfg, rng)
    assert np.isfinite(train_loss) and np.isfinite(val_loss)
    assert all(p.dtype == torch.float32 for p in learner.net.parameters())
    fp32 = Learner(cfg.replace(precision="fp32"), PIXELS, gym.spaces.Box(-1, 1, (1,), np.float32))
    rng = np.random.default_rng(0)
    training.fit(fp32, rng.integers(0, 256, (50, 16, 16, 3), dtype=np.uint8),
                 rng.uniform(-1, 1, (50, 1)).astype(np.float32), cfg.replace(precision="fp32"), rng)
    assert not torch.equal(_weights(learner), _weights(fp32))  # autocast did change the arithmetic


def test_a_resumed_finetune_run_continues_from_its_checkpoint(tmp_path):
    """The loop marks a loaded learner as fitted: resuming equals running straight through."""
    cfg = tiny(fit="finetune", finetune_epochs=1, iterations=3)
    straight = run(cfg, tmp_path / "straight", progress=False)
    run(cfg.replace(iterations=1), tmp_path / "resumed", progress=False)
    resumed = run(cfg, tmp_path / "resumed", resume=True, progress=False)
    strip = [[{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in r.metrics]
             for r in (straight, resumed)]
    assert strip[0] == strip[1]
