"""Meta-World (``dadagger/MetaWorld-v0``, ``--expert metaworld:TASK``): episodes a function of the
reset seed, the scripted expert succeeding, success recorded, a run reproducing itself.

Meta-World pins mujoco 3.3.0, so these tests run in a virtual environment of their own
(.ci/run's `.venv-metaworld`, installed with ".[test,metaworld]" in one pip call)."""

import json

import numpy as np
import pytest

pytest.importorskip(
    "metaworld", reason="Meta-World runs in its own venv (.ci/run: .venv-metaworld)"
)

from dadagger import RunConfig, run
from dadagger.algorithm.evaluation import evaluate_expert
from dadagger.envs import make_env, reset_reproduces
from dadagger.errors import UserError

TASK = {"task": "pick-place-v3"}


def test_mt1_alone_does_not_reproduce_and_the_adapter_does():
    import metaworld  # noqa: F401 (registers Meta-World/MT1)

    assert not reset_reproduces("Meta-World/MT1", 3, env_name="pick-place-v3")
    assert reset_reproduces("dadagger/MetaWorld-v0", 3, **TASK)
    env = make_env("dadagger/MetaWorld-v0", **TASK)
    starts = [env.reset(seed=s)[0] for s in (3, 4, 3)]
    assert np.array_equal(starts[0], starts[2]) and not np.array_equal(starts[0], starts[1])


def test_the_scripted_expert_succeeds_and_an_episode_ends_at_success():
    report = evaluate_expert(
        "dadagger/MetaWorld-v0",
        "metaworld:pick-place-v3",
        episodes=5,
        seed=1000,
        num_envs=1,
        env_kwargs=TASK,
    )
    assert report["success_rate"] >= 0.8, report
    assert report["episode_length_mean"] < 500, report


def test_a_short_run_records_success_and_reproduces_itself(tmp_path):
    cfg = RunConfig(
        env="dadagger/MetaWorld-v0",
        env_kwargs=TASK,
        expert="metaworld:pick-place-v3",
        iterations=1,
        initial_episodes=1,
        rollout_episodes=1,
        eval_episodes=1,
        num_envs=1,
        epochs=2,
        hidden=[32],
        members=3,
        alpha=0.1,
        max_episode_steps=60,
    )
    runs = [run(cfg, tmp_path / name, progress=False).metrics for name in ("a", "b")]
    assert all(row["eval_success_rate"] is not None for row in runs[0])
    drop = ("seconds", "time")
    same = [{k: v for k, v in row.items() if not any(d in k for d in drop)} for row in runs[0]]
    again = [{k: v for k, v in row.items() if not any(d in k for d in drop)} for row in runs[1]]
    assert json.dumps(same, sort_keys=True) == json.dumps(again, sort_keys=True)


def test_a_task_that_does_not_exist_is_refused():
    with pytest.raises(UserError, match="not a Meta-World task"):
        make_env("dadagger/MetaWorld-v0", task="no-such-task-v3")
    with pytest.raises(UserError, match="metaworld:no-such-task-v3: not a Meta-World task"):
        from dadagger.experts import load_expert

        load_expert("metaworld:no-such-task-v3")
