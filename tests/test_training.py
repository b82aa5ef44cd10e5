"""The fit: warm starts, early stopping, bf16 autocast, and where the weights live."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
import torch

from dadagger import run
from dadagger.config import FitConfig
from dadagger.learner import training
from dadagger.learner.model import Learner
from tests.conftest import learner_of, tiny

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
    return training.fit(learner, obs, actions, cfg.part(FitConfig), np.random.default_rng(seed))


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
    a = learner_of(cfg, OBS, ACT)
    torch.manual_seed(2)  # another init at construction: the fit must not depend on it
    b = learner_of(cfg, OBS, ACT)
    assert not torch.equal(_weights(a), _weights(b))
    assert _fit(a, cfg) == _fit(b, cfg)
    assert torch.equal(_weights(a), _weights(b)) and a.fitted and b.fitted


def test_finetune_starts_from_the_last_fit_and_scratch_does_not(monkeypatch):
    for fit, same in (("finetune", True), ("scratch", False)):
        cfg = tiny(fit=fit, epochs=3, finetune_epochs=1, lr=1e-12, patience=None)
        learner = learner_of(cfg, OBS, ACT)
        _fit(learner, cfg)
        before = _weights(learner)
        epochs = _count_epochs(monkeypatch)
        _fit(learner, cfg, seed=1)
        assert torch.allclose(_weights(learner), before, atol=1e-6) is same
        assert len(epochs) == (1 if fit == "finetune" else 3)  # finetune_epochs only for warm fits
        monkeypatch.undo()


@pytest.mark.parametrize("patience, epochs_run", [(None, 8), (2, 4), (3, 5)])
def test_patience_stops_after_epochs_without_improvement_and_keeps_the_best(
    monkeypatch, patience, epochs_run
):
    cfg = tiny(epochs=8, patience=patience)
    val = [1.0, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99]  # best at the second epoch
    epochs = _count_epochs(monkeypatch, val)
    learner = learner_of(cfg, OBS, ACT)
    _, val_loss = _fit(learner, cfg)
    assert len(epochs) == epochs_run and val_loss == 0.5


def test_best_epoch_weights_are_restored_after_an_early_stop(monkeypatch):
    """Stopping early keeps exactly the weights a full fit keeps when the best epoch is early."""
    val = [1.0, 0.5] + [0.6 + k / 100 for k in range(6)]
    results = []
    for patience in (None, 2):
        _count_epochs(monkeypatch, val)
        cfg = tiny(epochs=8, patience=patience)
        learner = learner_of(cfg, OBS, ACT)
        results.append((_fit(learner, cfg), _weights(learner)))
        monkeypatch.undo()
    assert results[0][0] == results[1][0] and torch.equal(results[0][1], results[1][1])


def test_bf16_fits_the_cnn_and_leaves_the_weights_fp32():
    cfg = tiny(
        precision="bf16", hidden=[8], cnn_channels=[4, 4], epochs=2, head="classification", bins=5
    )
    learner = learner_of(cfg, PIXELS, gym.spaces.Box(-1, 1, (1,), np.float32))
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 256, (50, 16, 16, 3), dtype=np.uint8)
    train_loss, val_loss = training.fit(
        learner, obs, rng.uniform(-1, 1, (50, 1)).astype(np.float32), cfg.part(FitConfig), rng
    )
    assert np.isfinite(train_loss) and np.isfinite(val_loss)
    assert all(p.dtype == torch.float32 for p in learner.net.parameters())
    fp32 = learner_of(
        cfg.replace(precision="fp32"), PIXELS, gym.spaces.Box(-1, 1, (1,), np.float32)
    )
    rng = np.random.default_rng(0)
    training.fit(
        fp32,
        rng.integers(0, 256, (50, 16, 16, 3), dtype=np.uint8),
        rng.uniform(-1, 1, (50, 1)).astype(np.float32),
        cfg.replace(precision="fp32").part(FitConfig),
        rng,
    )
    assert not torch.equal(_weights(learner), _weights(fp32))  # autocast did change the arithmetic


def test_a_resumed_finetune_run_continues_from_its_checkpoint(tmp_path):
    """The loop marks a loaded learner as fitted: resuming equals running straight through."""
    cfg = tiny(fit="finetune", finetune_epochs=1, iterations=3)
    straight = run(cfg, tmp_path / "straight", progress=False)
    run(cfg.replace(iterations=1), tmp_path / "resumed", progress=False)
    resumed = run(cfg, tmp_path / "resumed", resume=True, progress=False)
    strip = [
        [{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in r.metrics]
        for r in (straight, resumed)
    ]
    assert strip[0] == strip[1]


# --- what each fit option does -----------------------------------------------------------------


def _spy_loss(monkeypatch) -> list[dict]:
    """Record each training or validation loss call: its batch size, class and sample weights."""
    from dadagger.learner.model import ActionCoding

    calls, real = [], ActionCoding.loss

    def spy(self, outputs, targets, class_weights, sample_weights=None):
        calls.append(
            {
                "n": len(targets),
                "class_weights": class_weights,
                "sample_weights": sample_weights,
                "grad": torch.is_grad_enabled(),
            }
        )
        return real(self, outputs, targets, class_weights, sample_weights)

    monkeypatch.setattr(ActionCoding, "loss", spy)
    return calls


def test_the_fit_learns_a_smooth_function():
    cfg = tiny(epochs=40, hidden=[32, 32])
    learner = learner_of(cfg, OBS, ACT)
    _fit(learner, cfg)
    obs, actions = _data(200, seed=1)  # unseen states
    error = np.abs(learner.act(obs) - actions).mean()
    assert error < 0.2 * np.abs(actions).mean()  # predicting 0 errs by |actions|: ~0.66 here


@pytest.mark.parametrize("val_fraction, n, held_out", [(0.1, 200, 20), (0.0, 200, 0), (0.1, 9, 0)])
def test_val_fraction_holds_out_that_share_and_zero_trains_on_everything(
    monkeypatch, val_fraction, n, held_out
):
    """A fit on fewer than 10 samples holds none out either; without a validation split the
    validation loss is NaN."""
    cfg = tiny(epochs=3, val_fraction=val_fraction)
    calls = _spy_loss(monkeypatch)
    obs, actions = _data(n)
    learner = learner_of(cfg, OBS, ACT)
    train_loss, val_loss = training.fit(
        learner, obs, actions, cfg.part(FitConfig), np.random.default_rng(0)
    )
    trained = sum(c["n"] for c in calls if c["grad"])
    validated = sum(c["n"] for c in calls if not c["grad"])
    assert trained == 3 * (n - held_out) and validated == 3 * held_out
    assert np.isfinite(train_loss)
    assert np.isnan(val_loss) if held_out == 0 else np.isfinite(val_loss)


def test_class_weighting_weighs_each_class_by_one_over_its_count_plus_one(monkeypatch):
    """Weights 1/(count + 1) of the training split's classes, scaled to sum to the number of
    classes; on labels that the inputs cannot predict, 10% of them class 1, the unweighted fit
    always says class 0 and the weighted one often says 1."""
    space = gym.spaces.Discrete(3)
    rng = np.random.default_rng(0)
    obs, test_obs = rng.normal(size=(400, 3)), rng.normal(size=(400, 3))
    labels = (rng.uniform(size=400) < 0.1).astype(np.int64)  # class 2 never occurs
    said = {}
    for weighting in (False, True):
        cfg = tiny(epochs=20, class_weighting=weighting)
        calls = _spy_loss(monkeypatch)
        learner = learner_of(cfg, OBS, space)
        training.fit(learner, obs, labels, cfg.part(FitConfig), np.random.default_rng(0))
        weights = {
            None if c["class_weights"] is None else tuple(c["class_weights"].tolist())
            for c in calls
        }
        assert len(weights) == 1
        said[weighting] = (learner.act(test_obs) == 1).mean()
        monkeypatch.undo()
        if weighting:
            w = np.array(weights.pop())
            counts = w[2] / w - 1  # class 2 never occurs: 1/(0 + 1) is the unit of the others
            assert np.isclose(w.sum(), 3) and np.allclose(counts, np.rint(counts), atol=1e-3)
            assert np.rint(counts).sum() == 360 and 0 < np.rint(counts[1]) <= labels.sum()
        else:
            assert weights == {None}
    assert said[False] < 0.05 and said[True] > 0.1


def test_bootstrap_fits_each_member_on_its_own_resample_of_the_training_split(monkeypatch):
    cfg = tiny(uncertainty="bootstrap", members=4, epochs=2)
    calls = _spy_loss(monkeypatch)
    learner = learner_of(cfg, OBS, ACT)
    _fit(learner, cfg)
    per_epoch = len([c for c in calls if c["grad"]]) // 2
    first_epoch = [c["sample_weights"] for c in calls if c["grad"]][:per_epoch]
    counts = torch.cat(first_epoch, dim=1)  # (members, 180): draws of each training sample
    assert counts.shape == (4, 180) and counts.dtype == torch.float32
    assert torch.equal(counts.sum(dim=1), torch.full((4,), 180.0))  # the split's size
    assert (counts == 0).any(dim=1).all() and (counts > 1).any(dim=1).all()  # some out, some twice
    assert len({tuple(row.tolist()) for row in counts}) == 4  # each member its own
    assert all(c["sample_weights"] is None for c in calls if not c["grad"])  # validation: none
    split = training._bootstrap(10, np.arange(2, 10), 3, np.random.default_rng(0))
    assert torch.equal(split[:, :2], torch.zeros(3, 2))  # validation rows: never drawn
    assert torch.equal(split.sum(dim=1), torch.full((3,), 8.0))


def test_a_member_fits_only_the_samples_its_resample_holds():
    """With sample weights, a member's loss is its own weighted mean: zero weight, no pull."""
    from dadagger.learner.model import ActionCoding

    coding = ActionCoding.for_space(ACT, "regression", 20)
    outputs = torch.zeros(2, 3, 2, requires_grad=True)
    targets = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    weights = torch.tensor([[1.0, 0.0, 2.0], [0.0, 3.0, 0.0]])
    loss = coding.loss(outputs, targets, None, weights)
    expected = (1 * 1 + 0 * 4 + 2 * 9) / 3 + (3 * 4) / 3  # per member: mean of weight x mse
    assert torch.isclose(loss, torch.tensor(expected))
    loss.backward()
    grad = outputs.grad
    assert grad is not None and torch.equal(grad[0, 1], torch.zeros(2))
    assert torch.equal(grad[1, 0], torch.zeros(2)) and grad[1, 1].abs().sum() > 0


def _steps(monkeypatch) -> list[float]:
    """The learning rate at every optimiser step of the fits that follow."""
    lrs, real = [], torch.optim.Adam.step

    def step(self, *args, **kwargs):
        lrs.append(self.param_groups[0]["lr"])
        return real(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", step)
    return lrs


def test_fit_steps_fixes_a_fits_gradient_steps_whatever_the_dataset_size(monkeypatch):
    lrs = _steps(monkeypatch)
    counts = []
    for n in (100, 1000):
        obs, actions = _data(n)
        cfg = tiny(fit_steps=40, batch_size=32, val_fraction=0.0)
        training.fit(
            learner_of(cfg, OBS, ACT), obs, actions, cfg.part(FitConfig), np.random.default_rng(0)
        )
        counts.append(len(lrs))
        lrs.clear()
    # whole epochs: 100 rows are 4 minibatches (10 epochs), 1000 rows 32 (2 epochs)
    assert counts == [40, 64]


def test_a_cosine_schedule_anneals_the_learning_rate_to_zero_over_the_fit(monkeypatch):
    lrs = _steps(monkeypatch)
    cfg = tiny(epochs=5, lr=0.01, lr_schedule="cosine", batch_size=32, val_fraction=0.0)
    obs, actions = _data(128)
    training.fit(
        learner_of(cfg, OBS, ACT), obs, actions, cfg.part(FitConfig), np.random.default_rng(0)
    )
    assert len(lrs) == 20 and lrs[0] == pytest.approx(0.01)
    assert all(a > b for a, b in itertools.pairwise(lrs)) and lrs[-1] < 1e-3
    lrs.clear()
    training.fit(
        learner_of(tiny(epochs=2), OBS, ACT),
        obs,
        actions,
        tiny(epochs=2).part(FitConfig),
        np.random.default_rng(0),
    )
    assert set(lrs) == {tiny().lr}  # constant by default


def test_a_tanh_output_keeps_every_action_and_prediction_inside_the_bounds():
    space = gym.spaces.Box(np.array([-2, 0], np.float32), np.array([2, 1], np.float32))
    learner = learner_of(tiny(output="tanh", members=4), OBS, space)
    with torch.no_grad():
        for p in learner.net.parameters():
            p.mul_(100.0)  # raw outputs far outside the bounds
    obs = np.random.default_rng(0).normal(size=(64, 3))
    values = learner.coding.split(learner.net.sample(torch.as_tensor(obs), 4))
    assert (values >= torch.tensor([-2.0, 0.0])).all() and (
        values <= torch.tensor([2.0, 1.0])
    ).all()
    zero = learner.coding.split(torch.zeros(1, 1, 2))
    assert torch.equal(zero, torch.tensor([[[0.0, 0.5]]]))  # the bounds' midpoint
    with pytest.raises(Exception, match="finite Box bounds"):
        learner_of(tiny(output="tanh"), OBS, gym.spaces.Box(-np.inf, np.inf, (2,), np.float32))


def test_zero_iterations_is_behaviour_cloning_on_the_start_set(tmp_path):
    result = run(tiny(iterations=0, initial_steps=60), tmp_path / "bc", progress=False)
    (row,) = result.metrics
    assert row["iteration"] == 0 and row["cumulative_queries"] == row["dataset_size"] == 60
    assert row["eval_return_mean"] is not None
