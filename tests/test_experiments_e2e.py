"""Short real runs of the paper's two environments, through the same loop (seconds, not hours)."""

import numpy as np

from dadagger import RunConfig, run
from dadagger.storage.data import DatasetStore


def test_car_racing_two_iterations(tmp_path):
    cfg = RunConfig(
        env="dadagger/CarRacing-v0",
        expert="car-racing-pid",
        iterations=2,
        env_kwargs={"max_steps": 150, "action_repeat": 3, "obs_size": 48},
        initial_episodes=1,
        rollout_episodes=1,
        eval_episodes=1,
        num_envs=1,
        head="classification",
        bins=20,
        hidden=[16],
        dropout=0.5,
        members=10,
        alpha=0.2,
        epochs=1,
        batch_size=64,
        act="sample",
        class_weighting=True,
    )
    result = run(cfg, tmp_path, progress=False)
    data = DatasetStore(tmp_path / "dataset.h5")
    assert data["obs"].shape[1:] == (48, 48, 3) and data["expert_input"].shape[1] == 17
    assert [r["queries"] for r in result.metrics[1:]] == [
        int(np.ceil(0.2 * r["visited_states"])) for r in result.metrics[1:]
    ]
    # 150 physics steps are far from a lap (~1,700: car-racing-paper.yaml): the episode ends at
    # the step limit or off the track, a failure the env reports (None: no success was read)
    assert result.metrics[-1]["eval_success_rate"] == 0.0
    assert np.abs(data["action"]).max() <= 1.0


def test_half_cheetah_two_iterations(tmp_path):
    cfg = RunConfig(
        env="HalfCheetah-v5",
        expert="half-cheetah-sac",
        iterations=2,
        max_episode_steps=200,
        initial_episodes=1,
        rollout_episodes=1,
        eval_episodes=1,
        num_envs=1,
        hidden=[256, 128],
        dropout=0.1,
        members=10,
        alpha=0.1,
        epochs=2,
    )
    result = run(cfg, tmp_path, progress=False)
    assert [r["queries"] for r in result.metrics] == [200, 20, 20]
    assert result.metrics[0]["eval_success_rate"] is None
