"""Query rules as objects: the registry, each rule's behaviour, budgets and start sets (the original
rules' fixed-seed runs are pinned in test_golden_runs.py)."""

import math

import numpy as np
import pytest
import torch

from dadagger import rules, run, selection
from dadagger.errors import UserError
from dadagger.experiments.sweep import normalise
from tests.conftest import tiny
from tests.test_golden_runs import columns_sha


def test_every_rule_is_listed_with_its_keys_and_one_is_recommended():
    listed = [rules.describe(name) for name in rules.RULES]
    assert {d["name"] for d in listed} >= {"dadagger", "random", "dagger", "threshold"}
    assert sum(d["recommended"] for d in listed) == 1
    assert rules.RECOMMENDED in rules.RULES
    assert rules.describe("dadagger")["keys"] == ["alpha", "members", "disagreement"]
    assert rules.describe("dagger")["keys"] == []
    assert all(d["description"] for d in listed)


@pytest.mark.parametrize("method", sorted(rules.RULES))
def test_every_rule_runs_and_the_expert_labels_exactly_what_it_selected(tmp_path, spy, method):
    extra = {"threshold": 0.002} if method == "threshold" else {}
    result = run(tiny(method=method, **extra), tmp_path, progress=False)
    from dadagger.data import DatasetStore

    data = DatasetStore(tmp_path / "dataset.h5")
    asked = np.concatenate(spy.batches)
    assert len(asked) == len(data) == result.metrics[-1]["cumulative_queries"]
    queried = data["source"] == 1
    loop_batches = list(spy.batches[-tiny().iterations :])
    assert np.array_equal(np.concatenate(loop_batches), data["obs"][queried])
    if method not in ("dagger", "threshold", "calibrated"):
        for row in result.metrics[1:]:
            assert row["queries"] == math.ceil(0.2 * row["visited_states"])


def test_a_users_rule_loads_from_a_file_and_a_bad_answer_is_refused(tmp_path, spy):
    path = tmp_path / "my_rule.py"
    path.write_text(
        "import numpy as np\n"
        "class Last:\n"
        "    description = 'the last state of the roll-out'\n"
        "    keys = ()\n"
        "    needs_scores = False\n"
        "    def select(self, scores, context, rng):\n"
        "        return np.array([len(scores) - 1])\n"
        "class Broken(Last):\n"
        "    def select(self, scores, context, rng):\n"
        "        return np.array([len(scores) + 5])\n"
    )
    result = run(tiny(method=f"{path}:Last"), tmp_path / "ok", progress=False)
    assert [r["queries"] for r in result.metrics[1:]] == [1, 1]
    with pytest.raises(UserError, match="outside"):
        run(tiny(method=f"{path}:Broken"), tmp_path / "bad", progress=False)
    with pytest.raises(UserError, match="not a built-in rule"):
        tiny(method="no-such-rule")


def test_sweep_normalisation_asks_the_rule():
    assert normalise(tiny(method="dagger", alpha=0.3)).alpha == 1.0
    assert normalise(tiny(method="random", members=7)).members == 1
    assert normalise(tiny(method="random", members=7, uncertainty="ensemble")).members == 7
    assert normalise(tiny(method="sliced", alpha=0.3, threshold=0.5)).threshold is None
    assert normalise(tiny(method="threshold", threshold=0.1, alpha=0.3)).alpha == 1.0
    assert normalise(tiny(method="novelty", members=7)).members == 1


def test_time_sliced_takes_the_top_of_each_slice():
    rng = np.random.default_rng(0)
    scores = np.concatenate([np.linspace(1, 2, 50), np.linspace(0, 0.5, 50)])  # one hot cluster
    picked = selection.time_sliced_top(scores, 0.04, rng)
    assert sorted(picked.tolist()) == [24, 49, 74, 99]  # the last (highest) state of each slice
    top = selection.top_alpha(scores, 0.04, rng)
    assert all(i >= 46 and i < 50 for i in top)  # top-alpha spends all four in one cluster


def test_weighted_k_center_spreads_and_prefers_uncertain_states():
    rng = np.random.default_rng(0)
    features = np.concatenate([rng.normal(0, 0.01, (50, 2)), rng.normal(5, 0.01, (50, 2))])
    weights = np.ones(100)
    picked = selection.weighted_k_center(features, weights, 2, rng)
    assert {int(p) // 50 for p in picked} == {0, 1}  # one from each cluster
    weights[7] = 10.0
    assert selection.weighted_k_center(features, weights, 1, rng)[0] == 7


def test_calibrated_rate_follows_the_target_then_falls_as_scores_drop():
    rng = np.random.default_rng(0)
    rule = rules.get("calibrated")
    first = rng.uniform(0, 1, 1000)
    ctx = rules.Context(iteration=1, alpha=0.1, threshold=None, episode=np.zeros(1000, int))
    assert abs(len(rule.select(first, ctx, rng)) - 100) <= 2
    confident = first * 0.5  # the learner became twice as sure everywhere
    ctx2 = rules.Context(
        iteration=2,
        alpha=0.1,
        threshold=None,
        episode=np.zeros(1000, int),
        past_scores=lambda: first,
    )
    assert len(rule.select(confident, ctx2, rng)) < 10


def test_novelty_picks_states_far_from_the_labelled_set():
    rng = np.random.default_rng(0)
    visited = np.array([[0.0], [0.1], [3.0], [0.05]])
    ctx = rules.Context(
        iteration=1,
        alpha=0.25,
        threshold=None,
        episode=np.zeros(4, int),
        features=lambda: visited,
        labelled_features=lambda: np.array([[0.0]]),
    )
    assert rules.get("novelty").select(np.full(4, np.nan), ctx, rng).tolist() == [2]
    both = rules.get("novel-disagreement").select(np.array([0.9, 0.1, 0.5, 0.2]), ctx, rng)
    assert both.tolist() == [2]  # second in disagreement, first in novelty


def test_budget_caps_the_labels_of_every_rule(tmp_path, spy):
    result = run(tiny(method="dagger", budget=40, initial_steps=25), tmp_path, progress=False)
    assert [r["queries"] for r in result.metrics] == [25, 15, 0]
    assert sum(len(b) for b in spy.batches) == 40  # nothing asked beyond the budget


def test_initial_steps_asks_the_expert_about_exactly_the_first_n_steps(tmp_path, spy):
    result = run(tiny(initial_steps=7, initial_episodes=3), tmp_path, progress=False)
    assert result.metrics[0]["queries"] == result.metrics[0]["dataset_size"] == 7
    assert sum(len(b) for b in spy.batches[:7]) == 7 and all(len(b) == 1 for b in spy.batches[:7])
    empty = run(tiny(initial_steps=0), tmp_path / "empty", progress=False)
    assert empty.metrics[0]["dataset_size"] == 0


def test_bootstrap_members_fit_their_own_resamples(tmp_path):
    from dadagger.training import _bootstrap

    counts = _bootstrap(20, np.arange(2, 20), 3, np.random.default_rng(0))
    assert counts.shape == (3, 20) and (counts[:, :2] == 0).all()
    assert (counts.sum(dim=1) == 18).all() and not torch.equal(counts[0], counts[1])
    result = run(tiny(uncertainty="bootstrap", members=3), tmp_path, progress=False)
    assert result.metrics[-1]["mean_score"] > 0


def test_missed_diagnostic_never_touches_the_dataset_and_dagger_misses_nothing(tmp_path):
    from dadagger.data import DatasetStore

    plain = run(tiny(method="dadagger"), tmp_path / "plain", progress=False)
    diag = run(tiny(method="dadagger", diagnose_missed=True), tmp_path / "diag", progress=False)
    a, b = (
        DatasetStore(tmp_path / "plain" / "dataset.h5"),
        DatasetStore(tmp_path / "diag" / "dataset.h5"),
    )
    assert columns_sha(a) == columns_sha(b)
    assert [r["queries"] for r in plain.metrics] == [r["queries"] for r in diag.metrics]
    rows = diag.metrics[1:]
    assert all(r["diagnostic_queries"] == r["visited_states"] for r in rows)
    assert all(0 <= r["wrong_share"] <= 1 for r in rows)
    dagger = run(
        tiny(method="dagger", diagnose_missed=True, wrong_tolerance=1e-6),
        tmp_path / "dagger",
        progress=False,
    )
    assert all(r["missed_wrong_share"] == 0.0 for r in dagger.metrics[1:])
    assert all(r["error_capture"] == pytest.approx(1.0) for r in dagger.metrics[1:])
    random = run(
        tiny(method="random", alpha=0.05, diagnose_missed=True, wrong_tolerance=1e-6),
        tmp_path / "random",
        progress=False,
    )
    assert all(r["missed_wrong_share"] > 0.5 for r in random.metrics[1:])
    assert all(0 < r["error_capture"] < 0.5 for r in random.metrics[1:])
    assert all(r.get("error_capture") is None for r in plain.metrics)  # measured only on request


def test_action_error_is_the_distance_in_units_of_the_range_or_a_class_mismatch():
    import gymnasium as gym

    from dadagger.learner import ActionCoding

    box = ActionCoding.for_space(gym.spaces.Box(-2, 2, (2,), np.float32), "auto", 0)
    err = box.error(np.array([[0.0, 0.0], [1.0, -1.0]]), np.array([[0.0, 0.0], [-1.0, 2.0]]))
    assert err == pytest.approx([0.0, np.hypot(2 / 4, 3 / 4)])
    classes = ActionCoding.for_space(gym.spaces.Discrete(3), "auto", 0)
    assert classes.error(np.array([0, 1, 2]), np.array([0, 2, 2])).tolist() == [0.0, 1.0, 0.0]
