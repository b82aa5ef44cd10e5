"""The loop's contract: honest queries, correct selection, determinism, resume."""

import json
import math
import os
import signal
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from dadagger import run
from dadagger.errors import UserError
from dadagger.storage.data import DatasetStore
from tests.conftest import tiny


def _dataset(path) -> DatasetStore:
    return DatasetStore(path / "dataset.h5")


@pytest.mark.parametrize(
    "method, extra",
    [("dadagger", {}), ("random", {}), ("dagger", {}), ("threshold", {"threshold": 0.002})],
)
def test_expert_is_called_exactly_on_the_selected_states(tmp_path, spy, method, extra):
    result = run(tiny(method=method, **extra), tmp_path, progress=False)
    data = _dataset(tmp_path)
    # batch 0 onwards: initial episodes are driven step by step, then one batch per iteration
    asked = np.concatenate(spy.batches)
    assert len(asked) == len(data) == result.metrics[-1]["cumulative_queries"]
    for row in result.metrics:
        rows = data["iteration"] == row["iteration"]
        assert row["queries"] == rows.sum()
    queried = data["source"] == 1
    iteration_batches = spy.batches[-(tiny().iterations) :]
    assert np.array_equal(
        np.concatenate(iteration_batches) if queried.any() else np.empty((0, 2)),
        data["obs"][queried],
    )
    if method == "dadagger":
        for row in result.metrics[1:]:
            assert row["queries"] == math.ceil(0.2 * row["visited_states"])
    if method == "dagger":
        for row in result.metrics[1:]:
            assert row["queries"] == row["visited_states"]


def test_alpha_one_reproduces_dagger(tmp_path):
    run(tiny(method="dagger"), tmp_path / "dagger", progress=False)
    run(tiny(method="dadagger", alpha=1.0), tmp_path / "dad", progress=False)
    a, b = _dataset(tmp_path / "dagger"), _dataset(tmp_path / "dad")
    assert np.array_equal(a["obs"], b["obs"]) and np.array_equal(a["action"], b["action"])


def test_same_config_and_seed_give_identical_results(tmp_path):
    cfg = tiny(act="sample", uncertainty="ensemble")
    results = [run(cfg, tmp_path / str(k), progress=False) for k in range(2)]
    strip = [
        [{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in r.metrics]
        for r in results
    ]
    assert strip[0] == strip[1]
    a, b = _dataset(tmp_path / "0"), _dataset(tmp_path / "1")
    assert a.checksum() == b.checksum()
    other = run(cfg.replace(seed=1), tmp_path / "2", progress=False)
    assert other.metrics[-1]["eval_return_mean"] != results[0].metrics[-1]["eval_return_mean"]


def test_dropout_is_on_while_training_and_scoring(tmp_path, monkeypatch):
    import torch

    seen: list[bool] = []
    original = torch.nn.Dropout.forward
    monkeypatch.setattr(
        torch.nn.Dropout,
        "forward",
        lambda self, x: (seen.append(self.training), original(self, x))[1],
    )
    from dadagger.learner import training

    phases: dict[str, list[bool]] = {}
    real_fit = training.fit

    def spying_fit(*args, **kw):
        seen.clear()
        out = real_fit(*args, **kw)
        phases.setdefault("fit", []).extend(seen)
        return out

    monkeypatch.setattr("dadagger.algorithm.loop.fit", spying_fit)
    from dadagger.learner.model import Learner

    real_scores = Learner.scores

    def spying_scores(self, obs):
        seen.clear()
        out = real_scores(self, obs)
        phases.setdefault("score", []).extend(seen)
        return out

    monkeypatch.setattr(Learner, "scores", spying_scores)
    run(tiny(dropout=0.2), tmp_path, progress=False)
    assert any(phases["fit"]) and all(phases["score"]) and phases["score"]


class _Marked(gym.Env):
    """Ends after 3 steps; its terminal observation is a marker that must never be labelled."""

    observation_space = gym.spaces.Box(-10, 10, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.done = 0, False
        return self.np_random.uniform(-1, 1, 2).astype(np.float32), {}

    def step(self, action):
        assert not self.done, "stepped after the end"
        self.t += 1
        self.done = self.t == 3
        obs = (
            np.full(2, -9.0, np.float32)
            if self.done
            else self.np_random.uniform(-1, 1, 2).astype(np.float32)
        )
        return obs, 0.0, self.done, False, {}


def test_terminal_and_autoreset_states_are_never_labelled(tmp_path, spy):
    gym.register("test/Marked-v0", entry_point=_Marked)
    result = run(
        tiny(env="test/Marked-v0", method="dagger", rollout_episodes=5), tmp_path, progress=False
    )
    data = _dataset(tmp_path)
    assert not (data["obs"] == -9.0).any()
    assert all(row["visited_states"] == 3 * 5 for row in result.metrics[1:])


def test_empty_start_runs_and_oneshot_refit_is_saved(tmp_path, spy):
    result = run(tiny(initial_episodes=0, iterations=2, oneshot=True), tmp_path, progress=False)
    assert result.metrics[0]["dataset_size"] == 0 and result.metrics[0]["queries"] == 0
    assert result.metrics[-1]["dataset_size"] > 0
    oneshot = json.loads((tmp_path / "oneshot.json").read_text())
    assert (
        oneshot["dataset_size"] == result.metrics[-1]["dataset_size"]
        and len(oneshot["eval_returns"]) == 2
    )
    n_calls = len(spy.batches)
    run(tiny(initial_episodes=0, iterations=2, oneshot=True), tmp_path, resume=True, progress=False)
    assert (
        len(spy.batches) == n_calls
        and json.loads((tmp_path / "oneshot.json").read_text()) == oneshot
    )


def test_test_episodes_evaluate_the_final_policy_on_unseen_seeds(tmp_path, monkeypatch, spy):
    import dadagger.algorithm.loop as loop

    seeds = []
    real = loop.run_episodes
    monkeypatch.setattr(
        loop,
        "run_episodes",
        lambda envs, driver, s, **kw: (seeds.append(list(s)), real(envs, driver, s, **kw))[1],
    )
    cfg = tiny(iterations=1, test_episodes=3, eval_seed=100, oneshot=True)
    result = run(cfg, tmp_path, progress=False)
    test, oneshot = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("test", "oneshot"))
    others = {
        s for batch in seeds if batch != [97, 98, 99] for s in batch
    }  # roll-outs, evaluations
    assert [97, 98, 99] in seeds and not others & {97, 98, 99} and {100, 101} <= others  # unseen
    assert (
        test["iteration"] == 1 and len(test["returns"]) == 3 and len(oneshot["test_returns"]) == 3
    )
    assert test["return_mean"] != result.metrics[-1]["eval_return_mean"]  # other episodes
    n_calls = len(spy.batches)
    run(cfg, tmp_path, resume=True, progress=False)  # finished: nothing is redone
    assert len(spy.batches) == n_calls and json.loads((tmp_path / "test.json").read_text()) == test
    run(cfg.replace(iterations=2), tmp_path, resume=True, progress=False)  # extended: redone
    assert json.loads((tmp_path / "test.json").read_text())["iteration"] == 2
    assert json.loads((tmp_path / "oneshot.json").read_text())["iteration"] == 2
    run(
        cfg.replace(iterations=2, test_episodes=4), tmp_path, resume=True, progress=False
    )  # more tests
    assert len(json.loads((tmp_path / "test.json").read_text())["returns"]) == 4
    assert len(json.loads((tmp_path / "oneshot.json").read_text())["test_returns"]) == 4
    with pytest.raises(UserError, match="already completed"):
        run(cfg.replace(iterations=1, test_episodes=4), tmp_path, resume=True, progress=False)
    with pytest.raises(UserError, match="below eval_seed"):
        tiny(test_episodes=5, eval_seed=4)


def test_discrete_and_image_envs_are_labelled_by_their_experts(tmp_path):
    from dadagger.envs.toy import chain_expert, pixel_point_expert

    chain = run(tiny(env="dadagger/Chain-v0", expert="chain"), tmp_path / "chain", progress=False)
    data = _dataset(tmp_path / "chain")
    assert data["action"].dtype == np.int64 and data["action"].shape == (len(data),)  # classes
    assert data["action"].tolist() == [chain_expert(obs) for obs in data["obs"]]
    assert [r["queries"] for r in chain.metrics[1:]] == [
        math.ceil(0.2 * r["visited_states"]) for r in chain.metrics[1:]
    ]
    assert all(r["eval_success_rate"] is None for r in chain.metrics)  # Chain reports no success
    pixels = tiny(
        env="dadagger/PixelPoint-v0", expert="pixel-point", hidden=[8], cnn_channels=[4, 4]
    )
    pixel = run(pixels, tmp_path / "pixel", progress=False)
    data = _dataset(tmp_path / "pixel")
    assert data["obs"].shape[1:] == (16, 16, 3) and data["obs"].dtype == np.uint8
    # the privileged expert labelled each image from the dot's true position beside it
    assert data["expert_input"].shape == (len(data), 1)
    assert np.array_equal(data["action"], pixel_point_expert(data["expert_input"]))
    # PixelPoint reports an outcome only when the dot leaves the image (a failure); an episode
    # cut at the 20-step limit reports none
    for row in pixel.metrics:
        assert row["eval_success_rate"] == (None if row["eval_episode_length"] == 20 else 0.0)


def test_existing_run_needs_resume_and_resume_of_finished_run_does_nothing(tmp_path, spy):
    run(tiny(), tmp_path, progress=False)

    def segments():
        return sorted((p.name, p.stat().st_mtime_ns) for p in (tmp_path / "dataset").iterdir())

    before = (tmp_path / "metrics.csv").read_bytes(), segments()
    n_batches = len(spy.batches)
    with pytest.raises(UserError, match="--resume"):
        run(tiny(), tmp_path, progress=False)
    run(tiny(), tmp_path, resume=True, progress=False)
    assert len(spy.batches) == n_batches
    assert before == ((tmp_path / "metrics.csv").read_bytes(), segments())
    with pytest.raises(UserError, match="differ from the saved config"):
        run(tiny(alpha=0.5), tmp_path, resume=True, progress=False)


def test_extending_a_finished_run_equals_running_it_straight(tmp_path):
    """2 iterations, then resumed to 3: bitwise the 3-iteration run (dataset columns, metrics
    but timings, checkpoints)."""
    cfg = tiny(iterations=3, act="sample")
    straight = run(cfg, tmp_path / "straight", progress=False).metrics
    run(cfg.replace(iterations=2), tmp_path / "extended", progress=False)
    extended = run(cfg, tmp_path / "extended", resume=True, progress=False).metrics
    assert _without_seconds(extended) == _without_seconds(straight) and len(straight) == 4
    a, b = _dataset(tmp_path / "straight"), _dataset(tmp_path / "extended")
    assert a.columns.keys() == b.columns.keys()
    for name in a.columns:
        assert a[name].dtype == b[name].dtype and a[name].tobytes() == b[name].tobytes(), name
    states = [
        json.loads((tmp_path / d / "state.json").read_text()) for d in ("straight", "extended")
    ]
    weights = [[c["sha256"] for c in state["checkpoints"]] for state in states]
    assert weights[0] == weights[1] and len(set(weights[0])) == 4


def test_a_run_from_before_a_new_config_key_still_resumes(tmp_path):
    run(tiny(iterations=1), tmp_path, progress=False)
    saved = json.loads((tmp_path / "config.json").read_text())
    del saved["oneshot"]  # as written by a version without that key
    (tmp_path / "config.json").write_text(json.dumps(saved))
    result = run(tiny(iterations=2), tmp_path, resume=True, progress=False)
    assert [r["iteration"] for r in result.metrics] == [0, 1, 2]


# --- the reported query count is the dataset's: what the expert labelled, once ----------------

LOGGED_EXPERT = """
import os
import numpy as np

class Logged:
    \"\"\"The point-mass expert, logging each batch's size (it runs in the expert's process).\"\"\"
    uses_privileged = False

    def __call__(self, inputs):
        with open(os.environ["EXPERT_LOG"], "a") as f:
            f.write(f"{len(inputs)}\\n")
        return np.clip(-2.5 * inputs, -1, 1)
"""
RUN = """import json, sys
from dadagger import RunConfig, run
run(RunConfig.from_dict(json.loads(sys.argv[1])), sys.argv[2], progress=False)
"""


def _without_seconds(metrics: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in metrics]


def test_reported_queries_are_the_labelled_states_and_diagnostic_answers_are_apart(tmp_path, spy):
    cfg = tiny(diagnose_missed=True, iterations=3)
    metrics = run(cfg, tmp_path, progress=False).metrics
    data = _dataset(tmp_path)
    # after iteration 0's step-by-step driving, each iteration asks for its labels, then
    # (diagnose_missed) about every visited state
    later = spy.batches[-2 * cfg.iterations :]
    labels, diagnostics = later[0::2], later[1::2]
    diagnostic = sum(row.get("diagnostic_queries", 0) for row in metrics)
    assert diagnostic == sum(row["visited_states"] for row in metrics[1:]) > 0
    asked = sum(len(b) for b in spy.batches)
    assert asked == metrics[-1]["cumulative_queries"] + diagnostic == len(data) + diagnostic
    cumulative = np.cumsum([row["queries"] for row in metrics]).tolist()
    assert [row["cumulative_queries"] for row in metrics] == cumulative
    for row, label, diag in zip(metrics[1:], labels, diagnostics, strict=True):
        assert np.array_equal(label, data["obs"][data["iteration"] == row["iteration"]])
        assert row["queries"] == len(label)
        assert row["diagnostic_queries"] == len(diag) == row["visited_states"]


# (crash point, what the killed process asked that the resumed one asks again)
QUERY_CRASHES = [
    ("write:2", "labels"),  # iteration 1's labels bought, their segment not yet renamed
    ("commit:2", "diagnostics"),  # iteration 1's labels on disk, its commit (and diagnostics) not
]


@pytest.mark.parametrize("crash, lost", QUERY_CRASHES)
def test_reported_queries_survive_a_sigkill_and_resume(tmp_path, spy, crash, lost):
    """Killed (SIGKILL) at ``crash`` and resumed, the run reports what an uninterrupted one does:
    the states whose labels reached the dataset, each once, whichever process bought them. Each
    process asked the expert about exactly the states it bought labels for, plus the diagnostic
    states of the iterations it ran (a killed iteration's are asked again; its commit counts
    them)."""
    (tmp_path / "logged.py").write_text(LOGGED_EXPERT)
    cfg = tiny(diagnose_missed=True, iterations=3, expert=f"{tmp_path / 'logged.py'}:Logged")
    reference = run(cfg, tmp_path / "ref", progress=False).metrics  # the spy answers in-process
    env = os.environ | {"DADAGGER_CRASH_AT": crash, "EXPERT_LOG": str(tmp_path / "killed.log")}
    args = [sys.executable, "-c", RUN, json.dumps(cfg.to_dict()), str(tmp_path / "run")]
    killed = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    on_disk = len(_dataset(tmp_path / "run"))  # labels the killed process bought and kept
    completed = json.loads((tmp_path / "run" / "state.json").read_text())["completed"]
    asked_by_killed = sum(int(n) for n in (tmp_path / "killed.log").read_text().split())
    spy.batches.clear()
    metrics = run(cfg, tmp_path / "run", resume=True, progress=False).metrics

    assert _without_seconds(metrics) == _without_seconds(reference)
    assert metrics[-1]["cumulative_queries"] == len(_dataset(tmp_path / "run"))
    queries = [row["queries"] for row in metrics]
    diagnostic = [row.get("diagnostic_queries", 0) for row in metrics]
    assert completed == 0 and on_disk == queries[0] + (queries[1] if lost == "diagnostics" else 0)
    asked_again = queries[1] if lost == "labels" else diagnostic[1]
    assert asked_by_killed == on_disk + asked_again
    asked_by_resumed = sum(len(b) for b in spy.batches)
    assert asked_by_resumed == metrics[-1]["cumulative_queries"] - on_disk + sum(diagnostic[1:])


def test_rollout_reset_options_reach_the_rollouts_only(tmp_path, monkeypatch):
    import dadagger.algorithm.loop as loop

    calls = []
    real = loop.run_episodes
    monkeypatch.setattr(
        loop,
        "run_episodes",
        lambda envs, driver, s, **kw: (
            calls.append((list(s), kw.get("reset_options"))),
            real(envs, driver, s, **{k: v for k, v in kw.items() if k != "reset_options"}),
        )[1],
    )
    cfg = tiny(iterations=2, test_episodes=2, rollout_reset_options={"start": "random"})
    run(cfg, tmp_path, progress=False)
    rollouts = {tuple(s) for s, opts in calls if opts == {"start": "random"}}
    others = [s for s, opts in calls if opts is None]
    assert len(rollouts) == 2 and len(others) >= 4  # 2 roll-outs; start set, evaluations, test
    assert not rollouts & {tuple(s) for s in others}
    calls.clear()
    run(tiny(iterations=1), tmp_path / "plain", progress=False)
    assert all(opts is None for _, opts in calls)  # the default passes no options at all


def test_oneshot_labels_refit_on_the_first_labels_in_the_order_the_rule_wanted(
    tmp_path, monkeypatch
):
    from dadagger.algorithm import evaluation
    from dadagger.algorithm.loop import Loop
    from dadagger.storage.runstate import RunState

    seen, shots = {}, []
    select, shot = Loop.select, evaluation.shot

    def spy_select(self, i, eps, scores):
        wanted = select(self, i, eps, scores)
        seen[i] = (len(self.store), eps.obs[wanted])
        return wanted

    def spy_shot(loop, rows, iteration):
        shots.append((iteration, rows))
        return shot(loop, rows, iteration)

    monkeypatch.setattr(Loop, "select", spy_select)
    monkeypatch.setattr(evaluation, "shot", spy_shot)
    cfg = tiny(method="kcenter", iterations=3, alpha=0.5, oneshot_labels=[10, 40, 47, 10_000])
    result = run(cfg, tmp_path, progress=False)
    cumulative = [m["cumulative_queries"] for m in result.metrics]
    saved = json.loads((tmp_path / "shots.json").read_text())
    assert [s["labels"] for s in saved] == [10, 40, 47]  # 10,000: never reached, no refit
    assert [s["iteration"] for s in saved] == [
        next(i for i, c in enumerate(cumulative) if c >= n) for n in (10, 40, 47)
    ]
    for (i, rows), record in zip(shots, saved, strict=True):
        before, wanted_obs = seen[i]
        assert len(rows) == record["labels"] and np.array_equal(rows[:before], np.arange(before))
        # the rest: this iteration's first labels in the rule's order, not in time order
        k = len(rows) - before
        taken = DatasetStore(tmp_path / "dataset").columns["obs"].take(rows[before:])
        assert np.array_equal(taken, wanted_obs[:k]) if i else k == len(rows)
        assert record["eval_return_mean"] is not None and len(record["eval_returns"]) == 2
    state = RunState.read(tmp_path)
    assert state is not None and list(state.shots) == saved  # committed with the iterations


def test_a_oneshot_at_a_label_count_draws_the_same_for_every_rule_of_a_seed(tmp_path):
    # within the start set (30 labels) every rule's first labels are the same: so is the refit
    records = []
    for method in ("random", "dagger", "kcenter"):
        run(tiny(method=method, oneshot_labels=[25]), tmp_path / method, progress=False)
        (record,) = json.loads((tmp_path / method / "shots.json").read_text())
        records.append({k: v for k, v in record.items() if k != "seconds"})
    assert records[0] == records[1] == records[2]
