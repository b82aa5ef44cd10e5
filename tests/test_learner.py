"""The learner's device: auto/cpu/cuda/mps placement, bitwise-equal CPU runs, and GPU weights
that load on a CPU. The CUDA tests skip where torch sees no GPU."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from dadagger import RunConfig, run
from dadagger.config import FitConfig
from dadagger.errors import UserError
from dadagger.learner import training
from dadagger.learner.model import resolve_device
from dadagger.storage.data import DatasetStore
from tests.conftest import learner_of, tiny

CUDA = torch.cuda.is_available()
MPS = bool(getattr(torch.backends, "mps", None) and torch.backends.mps.is_available())
needs_cuda = pytest.mark.skipif(not CUDA, reason="no CUDA device")
cpu_only = pytest.mark.skipif(CUDA or MPS, reason="auto picks an accelerator here")


def _pixels(**changes) -> RunConfig:
    return tiny(
        env="dadagger/PixelPoint-v0",
        expert="pixel-point",
        hidden=[8],
        cnn_channels=[4, 4],
        act="sample",
        **changes,
    )


def _outcome(path, result) -> tuple:
    rows = [{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in result.metrics]
    state = json.loads((path / "state.json").read_text())
    return (
        rows,
        DatasetStore(path / "dataset.h5").checksum(),
        [c["sha256"] for c in state["checkpoints"]],
    )


@cpu_only
def test_device_auto_and_cpu_give_bitwise_identical_runs_on_a_cpu_only_machine(tmp_path):
    outcomes = [
        _outcome(tmp_path / d, run(_pixels(device=d), tmp_path / d, progress=False))
        for d in ("cpu", "auto")
    ]
    assert outcomes[0] == outcomes[1]
    seed1 = run(_pixels(device="cpu", seed=1), tmp_path / "seed1", progress=False)
    assert (
        _outcome(tmp_path / "seed1", seed1)[1] != outcomes[0][1]
    )  # the comparison can see a change


def test_auto_resolves_to_what_torch_sees():
    expected = "cuda" if CUDA else "mps" if MPS else "cpu"
    assert resolve_device("auto").type == expected and resolve_device("cpu").type == "cpu"


@pytest.mark.parametrize("name, present", [("cuda", CUDA), ("mps", MPS)])
def test_an_absent_device_is_a_user_error(name, present):
    if present:
        pytest.skip(f"{name} is present here")
    with pytest.raises(UserError, match=f"--device {name}"):
        resolve_device(name)


def test_an_unknown_device_name_is_rejected_by_the_config():
    with pytest.raises(UserError, match="device must be one of auto, cpu, cuda, mps"):
        tiny(device="tpu")


@needs_cuda
def test_cuda_places_fitting_scoring_and_acting_on_the_gpu():
    cfg = _pixels(device="cuda", epochs=2)
    obs_space = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
    learner = learner_of(cfg, obs_space, gym.spaces.Box(-1, 1, (2,), np.float32))
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 256, (40, 16, 16, 3), dtype=np.uint8)
    actions = rng.uniform(-1, 1, (40, 2)).astype(np.float32)
    losses = training.fit(learner, obs, actions, cfg.part(FitConfig), rng)
    assert all(np.isfinite(losses))
    assert all(p.device.type == "cuda" for p in learner.net.parameters())
    actions, scores = learner.act(obs[:4]), learner.scores(obs)
    assert isinstance(actions, np.ndarray) and actions.shape == (4, 2)
    assert isinstance(scores, np.ndarray) and scores.shape == (40,)


@needs_cuda
def test_weights_saved_from_a_cuda_run_load_and_resume_on_the_cpu(tmp_path):
    run(_pixels(device="cuda", iterations=1), tmp_path, progress=False)
    state = json.loads((tmp_path / "state.json").read_text())
    weights = torch.load(
        tmp_path / state["checkpoints"][-1]["file"], map_location="cpu", weights_only=True
    )
    assert all(t.device.type == "cpu" for t in weights.values())
    result = run(_pixels(device="cuda", iterations=2), tmp_path, resume=True, progress=False)
    assert [r["iteration"] for r in result.metrics] == [0, 1, 2]
    cpu = learner_of(
        _pixels(device="cpu"),
        gym.spaces.Box(0, 255, (16, 16, 3), np.uint8),
        gym.spaces.Box(-1, 1, (2,), np.float32),
    )
    cpu.net.load_state_dict(weights)
