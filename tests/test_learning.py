"""Each env family learns: DAgger and the recommended rule reach a stated return (the learning
tier: ``pytest -m learning``, run by CI).

A bar is a share of the way from doing nothing to the expert on the run's own evaluation
episodes, ``(return - null) / (expert - null)``, both references measured by the test on those
episodes. Each bar sits a clear margin below the shares that seeds 0, 1 and 2 reached when it was
set (beside each family: DAgger, kcenter, the recommended rule then, and sliced, the one before
it; CPU, one torch thread); the test runs seed 0.

Car Racing is left out: an iteration of its presets is minutes of CNN fitting and lap
evaluation on a CPU, too slow even for this suite; ``test_experiments_e2e`` runs it briefly.
"""

from __future__ import annotations

import tempfile

import gymnasium as gym
import numpy as np
import pytest

from dadagger import RunConfig, run
from dadagger.algorithm.evaluation import evaluate_expert
from dadagger.algorithm.rollout import run_episodes
from dadagger.envs import make_env
from dadagger.experiments.records import RECOMMENDED

pytestmark = pytest.mark.learning

TOY = {
    "initial_episodes": 1,
    "rollout_episodes": 2,
    "eval_episodes": 10,
    "num_envs": 2,
    "hidden": [32, 32],
    "activation": "tanh",  # the recipe the bars were stated with (before issue #26's defaults)
    "lr_schedule": "constant",
    "epochs": 60,
    "members": 5,
    "alpha": 0.2,
}
# the half-cheetah-paper preset's learner and fit recipe, 10 iterations, 3 evaluation episodes
CHEETAH = {
    "env": "HalfCheetah-v5",
    "expert": "half-cheetah-sac",
    "iterations": 10,
    "initial_episodes": 2,
    "rollout_episodes": 1,
    "eval_episodes": 3,
    "num_envs": 3,
    "hidden": [256, 128],
    "activation": "tanh",
    "dropout": 0.1,
    "lr": 0.001,
    "lr_schedule": "constant",
    "batch_size": 64,
    "epochs": 30,
    "fit": "finetune",
    "finetune_epochs": 3,
    "patience": 3,
    "eval_every": 2,
    "members": 10,
    "alpha": 0.2,
}

# family: (config, bar); the shares measured at the final iteration for seeds 0, 1, 2
FAMILIES = {
    # vector obs, Box actions. Expert -1.14, doing nothing -21.5. DAgger 0.99 0.99 0.99, kcenter
    # 0.99 0.98 0.99, sliced 0.99 0.99 0.99; every evaluation episode a success, as the expert's
    "point-mass": (
        RunConfig(env="dadagger/PointMass-v0", expert="point-mass", iterations=4, **TOY),
        0.8,
    ),
    # Discrete actions. Expert -1.30, staying put -8.13. DAgger 0.98 1.00 0.98, kcenter 0.92 0.96
    # 0.90, sliced 0.98 0.95 0.94
    "chain": (
        RunConfig(
            env="dadagger/Chain-v0", expert="chain", iterations=6, **TOY | {"rollout_episodes": 4}
        ),
        0.8,
    ),
    # 16x16 images, privileged expert. Expert -1.42, doing nothing -11.8. DAgger 0.91 0.92 0.93,
    # kcenter 0.89 0.89 0.90, sliced 0.97 0.92 0.90; lower bar: returns swing from one iteration
    # to the next here (down to 0.74 at iteration 5 of 8)
    "pixel-point": (
        RunConfig(
            env="dadagger/PixelPoint-v0",
            expert="pixel-point",
            iterations=8,
            **TOY | {"rollout_episodes": 4, "hidden": [32], "cnn_channels": [8, 8], "epochs": 40},
        ),
        0.7,
    ),
    # MuJoCo, the SAC expert. Expert 6,184, doing nothing -0.1. DAgger 0.84 0.92 0.92, kcenter
    # 0.80 0.89 0.81, sliced 0.87 0.78 0.81 (iteration 0, the start set's clone: 0.02 0.04 0.20)
    "half-cheetah": (RunConfig(**CHEETAH), 0.65),
}


def _do_nothing(space: gym.spaces.Space):
    if isinstance(space, gym.spaces.Discrete):  # Chain: action 1 stays put
        return lambda obs, _: np.ones(len(obs), np.int64)
    assert isinstance(space, gym.spaces.Box)
    return lambda obs, _: np.zeros((len(obs), *space.shape), space.dtype)


@pytest.mark.parametrize("method", ["dagger", RECOMMENDED])
@pytest.mark.parametrize("family", list(FAMILIES))
def test_the_learner_reaches_the_bar(family, method):
    cfg, bar = FAMILIES[family]
    cfg = cfg.replace(method=method)
    episodes = range(cfg.eval_seed, cfg.eval_seed + cfg.eval_episodes)  # the run's evaluation
    expert = evaluate_expert(
        cfg.env, cfg.expert, episodes=cfg.eval_episodes, seed=cfg.eval_seed, timeout=None
    )["return_mean"]
    env = make_env(cfg.env)
    null = float(
        np.mean(
            run_episodes(
                [env], _do_nothing(env.action_space), episodes, record_expert_input=False
            ).returns
        )
    )
    with tempfile.TemporaryDirectory() as out:
        final = run(cfg, out, progress=False).metrics[-1]
    reached = final["eval_return_mean"]
    share = (reached - null) / (expert - null)
    assert share >= bar, (
        f"{family} {method}: return {reached:.2f}, {share:.2f} of the way from "
        f"doing nothing ({null:.2f}) to the expert ({expert:.2f})"
    )
    if final["eval_success_rate"] is not None:  # PointMass: the expert succeeds in every episode
        assert final["eval_success_rate"] >= 0.8
