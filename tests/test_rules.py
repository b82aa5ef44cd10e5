"""Query rules as objects: the registry, each rule's behaviour, budgets and start sets (the original
rules' fixed-seed runs are pinned in test_golden_runs.py)."""

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from dadagger import run
from dadagger.algorithm import rules, selection
from dadagger.config import RuleConfig
from dadagger.errors import UserError
from dadagger.experiments.records import RECOMMENDED, describe_rule, parse_metrics
from dadagger.experiments.sweep import normalise
from tests.conftest import tiny
from tests.test_golden_runs import columns_sha


def test_every_rule_is_listed_with_its_keys_and_one_is_recommended():
    listed = [describe_rule(name) for name in rules.RULES]
    assert {d["name"] for d in listed} >= {"dadagger", "random", "dagger", "threshold"}
    assert sum(d["recommended"] for d in listed) == 1
    assert RECOMMENDED in rules.RULES
    assert describe_rule("dadagger")["keys"] == ["alpha", "members", "disagreement"]
    assert describe_rule("dagger")["keys"] == []
    assert all(d["description"] for d in listed)


def test_a_rule_is_built_with_its_parameters_from_the_config():
    assert rules.KCenter(alpha=0.1).get_params() == {"alpha": 0.1}
    assert rules.from_config(tiny(method="kcenter", alpha=0.3).part(RuleConfig)) == rules.KCenter(
        alpha=0.3
    )
    assert rules.from_config(tiny(method="dagger", alpha=0.3).part(RuleConfig)) == rules.Dagger()
    assert rules.from_config(
        tiny(method="threshold", threshold=0.5).part(RuleConfig)
    ) == rules.Threshold(threshold=0.5)
    with pytest.raises(UserError, match="method=threshold needs --threshold"):
        tiny(method="threshold")
    with pytest.raises(ValueError, match=r"alpha must be in \(0, 1\]"):
        rules.TopAlpha(alpha=0.0)
    with pytest.raises(UserError, match="method=kcenter takes no window"):
        tiny(method="kcenter", rule_kwargs={"window": 3})
    with pytest.raises(UserError, match="alpha is a config key of its own"):
        tiny(method="kcenter", rule_kwargs={"alpha": 0.3})


def test_the_base_class_checks_every_answer_and_requires_a_name():
    class Answers(rules.Rule):
        name = "answers"
        needs_scores = False

        def __init__(self, answer):
            self.answer = answer

        def _select(self, scores, context, rng):
            return self.answer

    ctx = rules.Context(iteration=1, episode=np.zeros(4, int))
    assert Answers([3, 0]).select(np.zeros(4), ctx, None).tolist() == [3, 0]
    assert Answers([]).select(np.zeros(4), ctx, None).dtype == int
    for bad, why in [([4], "outside"), ([1, 1], "repeated"), ([-1], "outside")]:
        with pytest.raises(UserError, match=f"rule answers: .*{why}"):
            Answers(bad).select(np.zeros(4), ctx, None)
    with pytest.raises(UserError, match="1-D array of indices"):
        Answers([0.5]).select(np.zeros(4), ctx, None)
    with pytest.raises(TypeError, match="a rule needs a name"):

        class Nameless(rules.Rule):
            def _select(self, scores, context, rng):
                return []

    with pytest.raises(TypeError, match="implement _select"):

        class Unchecked(rules.Rule):
            name = "unchecked"

            def select(self, scores, context, rng):
                return []


@pytest.mark.parametrize("method", sorted(rules.RULES))
def test_every_rule_runs_and_the_expert_labels_exactly_what_it_selected(tmp_path, spy, method):
    extra = {"threshold": 0.002} if method == "threshold" else {}
    result = run(tiny(method=method, **extra), tmp_path, progress=False)
    from dadagger.storage.data import DatasetStore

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
        "from dadagger.algorithm.rules import Rule\n"
        "class Last(Rule):\n"
        "    name = 'last'\n"
        "    needs_scores = False\n"
        "    def _select(self, scores, context, rng):\n"
        "        return np.array([len(scores) - 1])\n"
        "class Broken(Last):\n"
        "    def _select(self, scores, context, rng):\n"
        "        return np.array([len(scores) + 5])\n"
        "class OldStyle:\n"
        "    name = 'old'\n"
        "    def select(self, scores, context, rng):\n"
        "        return np.array([0])\n"
    )
    result = run(tiny(method=f"{path}:Last"), tmp_path / "ok", progress=False)
    assert [r["queries"] for r in result.metrics[1:]] == [1, 1]
    with pytest.raises(UserError, match=r"rule last: select.* outside"):
        run(tiny(method=f"{path}:Broken"), tmp_path / "bad", progress=False)
    with pytest.raises(UserError, match="not a built-in rule"):
        tiny(method="no-such-rule")
    with pytest.raises(
        UserError, match=r"not a rule \(a subclass of dadagger\.algorithm\.rules\.Rule"
    ):
        tiny(method=f"{path}:OldStyle")
    nameless = tmp_path / "nameless.py"
    nameless.write_text(
        "from dadagger.algorithm.rules import Rule\n"
        "class Nameless(Rule):\n"
        "    def _select(self, scores, context, rng):\n"
        "        return [0]\n"
    )
    with pytest.raises(UserError, match="Nameless: a rule needs a name"):
        tiny(method=f"{nameless}:Nameless")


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
    rule = rules.Calibrated(alpha=0.1)
    first = rng.uniform(0, 1, 1000)
    ctx = rules.Context(iteration=1, episode=np.zeros(1000, int))
    assert abs(len(rule.select(first, ctx, rng)) - 100) <= 2
    confident = first * 0.5  # the learner became twice as sure everywhere
    ctx2 = rules.Context(iteration=2, episode=np.zeros(1000, int), past_scores=lambda: first)
    assert len(rule.select(confident, ctx2, rng)) < 10


def test_novelty_picks_states_far_from_the_labelled_set():
    rng = np.random.default_rng(0)
    visited = np.array([[0.0], [0.1], [3.0], [0.05]])
    ctx = rules.Context(
        iteration=1,
        episode=np.zeros(4, int),
        features=lambda: visited,
        labelled_features=lambda: np.array([[0.0]]),
    )
    assert rules.Novelty(alpha=0.25).select(np.full(4, np.nan), ctx, rng).tolist() == [2]
    both = rules.NovelDisagreement(alpha=0.25).select(np.array([0.9, 0.1, 0.5, 0.2]), ctx, rng)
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
    from dadagger.learner.training import _bootstrap

    counts = _bootstrap(20, np.arange(2, 20), 3, np.random.default_rng(0))
    assert counts.shape == (3, 20) and (counts[:, :2] == 0).all()
    assert (counts.sum(dim=1) == 18).all() and not torch.equal(counts[0], counts[1])
    result = run(tiny(uncertainty="bootstrap", members=3), tmp_path, progress=False)
    assert result.metrics[-1]["mean_score"] > 0


def test_missed_diagnostic_never_touches_the_dataset_and_dagger_misses_nothing(tmp_path):
    from dadagger.storage.data import DatasetStore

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

    from dadagger.learner.model import ActionCoding

    box = ActionCoding.for_space(gym.spaces.Box(-2, 2, (2,), np.float32), "auto", 0)
    err = box.error(np.array([[0.0, 0.0], [1.0, -1.0]]), np.array([[0.0, 0.0], [-1.0, 2.0]]))
    assert err == pytest.approx([0.0, np.hypot(2 / 4, 3 / 4)])
    classes = ActionCoding.for_space(gym.spaces.Discrete(3), "auto", 0)
    assert classes.error(np.array([0, 1, 2]), np.array([0, 2, 2])).tolist() == [0.0, 1.0, 0.0]


EVERY_KTH = '''\
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dadagger.algorithm.rules import Rule


@dataclass(frozen=True, kw_only=True)
class EveryKth(Rule):
    """every k-th visited state"""

    name = "every-kth"
    needs_scores = False
    k: int = 2

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")

    def _select(self, scores, context, rng):
        return np.arange(0, len(scores), self.k)
'''


_TINY_SWEEP_BASE = {
    "iterations": 1,
    "epochs": 2,
    "hidden": [16],
    "rollout_episodes": 1,
    "eval_episodes": 2,
    "num_envs": 2,
}


_TINY_YAML = "iterations: 1\nepochs: 2\nhidden: [16]\nnum_envs: 2\neval_episodes: 2\n"


def test_a_new_rule_with_its_own_hyperparameter_is_one_file(tmp_path, monkeypatch):
    """The rule file (written here) and this test are all a new rule with a new hyperparameter
    touches: the config file, the flags, a run, a sweep and its report take ``k``."""
    from typer.testing import CliRunner

    from dadagger.experiments.records import configurations, display_names, read_sweep_dir
    from dadagger.experiments.report import write_report
    from dadagger.experiments.sweep import parse_sweep, run_sweep
    from dadagger.interfaces.cli import app

    rule_file = tmp_path / "every_kth.py"
    rule_file.write_text(EVERY_KTH)
    spec = f"{rule_file}:EveryKth"
    assert rules.from_config(
        tiny(method=spec, rule_kwargs={"k": 3}).part(RuleConfig)
    ).get_params() == {"k": 3}
    with pytest.raises(UserError, match="k must be >= 1, got 0"):
        tiny(method=spec, rule_kwargs={"k": 0})
    with pytest.raises(UserError, match="rule_kwargs k must be int, got 'three'"):
        tiny(method=spec, rule_kwargs={"k": "three"})

    # a config file gives k=5, the flag wins with k=3
    config = tmp_path / "run.yaml"
    config.write_text(f"method: {spec}\nrule_kwargs: {{k: 5}}\n{_TINY_YAML}")
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(
        app, ["run", "--config", str(config), "--rule-kwargs", "k=3", "--out", "r", "--quiet"]
    )
    assert result.exit_code == 0, result.output
    saved = json.loads((tmp_path / "r" / "config.json").read_text())
    assert saved["rule_kwargs"] == {"k": 3}
    rows = parse_metrics((tmp_path / "r" / "metrics.csv").read_text())
    assert rows[1]["queries"] == math.ceil(rows[1]["visited_states"] / 3)

    # a sweep varies k: one run per value, named by it, and the report labels each
    sweep = parse_sweep(
        {
            "base": {**_TINY_SWEEP_BASE, "method": spec},
            "grid": [{"rule_kwargs": [{"k": 2}, {"k": 4}]}, {"method": "dagger"}],
            "seeds": [0],
        }
    )
    names = [name for name, _ in sweep.runs]
    assert names == ["every-kth-k2-s0", "every-kth-k4-s0", "dagger-s0"]
    outcome = run_sweep(sweep, tmp_path / "sw", workers=2, progress=False, log=lambda _: None)
    assert len(outcome.finished) == 3 and not outcome.failed
    write_report(tmp_path / "sw")
    assert "| every-kth-k4 | 1 |" in (tmp_path / "sw" / "report.md").read_text()
    confs = configurations(read_sweep_dir(tmp_path / "sw")[1])
    assert sorted(display_names(confs).values()) == ["dagger", "every-kth k=2", "every-kth k=4"]
    for name, k in zip(names[:2], (2, 4), strict=True):
        run_rows = parse_metrics((tmp_path / "sw" / "runs" / name / "metrics.csv").read_text())
        assert all(r["queries"] == math.ceil(r["visited_states"] / k) for r in run_rows[1:])


def test_a_random_rules_other_stream_draws_other_states_and_stream_0_is_the_runs_own():
    from dadagger.algorithm.rules import Context, RandomAlpha

    ctx = Context(iteration=1, episode=np.zeros(200, int))

    def picks(**kw):
        rule = RandomAlpha(alpha=0.1, **kw)
        return rule.select(np.full(200, np.nan), ctx, np.random.default_rng(7)).tolist()

    assert picks() == picks(stream=0) == picks()
    assert picks(stream=1) != picks() and picks(stream=1) == picks(stream=1)
    assert picks(stream=1) != picks(stream=2) and len(picks(stream=1)) == 20


def test_predicted_error_ranks_states_like_past_high_error_states_first():
    rng = np.random.default_rng(0)
    # the learner of their time erred much near x=5 and little near x=0
    past = rules.PastErrors(
        features=np.array([[0.0], [0.1], [5.0], [5.1]]),
        errors=np.array([0.1, 0.1, 2.0, 2.2]),
        iteration=np.array([1, 1, 2, 2]),
    )
    visited = np.array([[0.05], [4.9], [0.2], [5.2], [-0.1]])
    scores = np.array([0.9, 0.1, 0.8, 0.2, 0.7])  # disagreement says otherwise
    ctx = rules.Context(
        iteration=3, episode=np.zeros(5, int), features=lambda: visited, past_errors=lambda: past
    )
    rule = rules.PredictedError(alpha=0.4, neighbours=2)
    assert sorted(rule.select(scores, ctx, rng).tolist()) == [1, 3]
    first = rules.Context(iteration=1, episode=np.zeros(5, int), features=lambda: visited)
    assert rule.select(scores, first, rng).tolist() == [0, 2]  # no past errors: disagreement
    with pytest.raises(ValueError, match="neighbours must be >= 1"):
        rules.PredictedError(neighbours=0)
    assert selection.nearest_mean(visited, past.features, past.errors, 9) == pytest.approx(
        [1.1] * 5
    )


def test_novel_error_wants_both_a_predicted_error_and_distance_from_the_labelled_set():
    rng = np.random.default_rng(0)
    past = rules.PastErrors(np.array([[0.0], [5.0]]), np.array([0.1, 2.0]), np.array([1, 1]))
    visited = np.array([[0.1], [4.9], [0.2], [5.5], [-3.0]])
    labelled = np.array([[0.0], [5.0]])
    ctx = rules.Context(
        iteration=2,
        episode=np.zeros(5, int),
        features=lambda: visited,
        labelled_features=lambda: labelled,
        past_errors=lambda: past,
    )
    scores = np.full(5, np.nan)  # it reads no disagreement
    # 3: near the high errors and the farthest of those from the labelled set
    assert rules.NovelError(alpha=0.2, neighbours=1).select(scores, ctx, rng).tolist() == [3]
    first = rules.Context(
        iteration=1,
        episode=np.zeros(5, int),
        features=lambda: visited,
        labelled_features=lambda: labelled,
    )
    assert rules.NovelError(alpha=0.2).select(scores, first, rng).tolist() == [4]  # novelty


def test_failure_aware_picks_the_states_before_a_failed_end_and_ignores_a_time_limit():
    rng = np.random.default_rng(0)
    episode = np.repeat([0, 1, 2, 3], 10)  # 0 fell, 1 hit its time limit, 2 succeeded, 3 fell
    ends = rules.EpisodeEnds(
        terminated=np.array([True, False, True, True]),
        truncated=np.array([False, True, False, False]),
        success=np.array([np.nan, np.nan, 1.0, 0.0]),
    )
    scores = np.linspace(1.0, 0.0, 40)  # disagreement alone would take episode 0's first states
    ctx = rules.Context(iteration=1, episode=episode, episode_ends=lambda: ends)
    picked = rules.FailureAware(alpha=0.1, window=2).select(scores, ctx, rng)
    assert picked.tolist() == [9, 39, 8, 38]  # the last 2 of each fall, nearest the end first
    more = rules.FailureAware(alpha=0.2, window=2).select(scores, ctx, rng)
    assert more[:4].tolist() == [9, 39, 8, 38] and more[4:].tolist() == [0, 1, 2, 3]
    nothing_failed = rules.EpisodeEnds(ends.terminated & False, ends.truncated, ends.success)
    calm = rules.Context(iteration=1, episode=episode, episode_ends=lambda: nothing_failed)
    assert rules.FailureAware(alpha=0.1).select(scores, calm, rng).tolist() == [0, 1, 2, 3]
    with pytest.raises(UserError, match=r"Context\.episode_ends"):  # a Context built without them
        rules.FailureAware().select(scores, rules.Context(iteration=1, episode=episode), rng)


def test_action_change_picks_where_the_last_fit_moved_the_action_most():
    rng = np.random.default_rng(0)
    scores = np.array([0.9, 0.1, 0.5, 0.2])
    change = np.array([0.0, 3.0, 0.1, 2.0])
    ctx = rules.Context(iteration=2, episode=np.zeros(4, int), action_change=lambda: change)
    assert rules.ActionChange(alpha=0.5).select(scores, ctx, rng).tolist() == [1, 3]
    first = rules.Context(iteration=1, episode=np.zeros(4, int))  # no learner before: disagreement
    assert rules.ActionChange(alpha=0.5).select(scores, first, rng).tolist() == [0, 2]


SEEN: list = []


@dataclass(frozen=True, kw_only=True)
class Recorder(rules.AlphaRule):
    """random querying that keeps what the loop gave it (for the test below)"""

    name = "recorder"
    needs_scores = False

    def _select(self, scores, context, rng):
        SEEN.append(
            (
                context.iteration,
                context.past_errors(),
                context.action_change(),
                context.episode_ends(),
            )
        )
        return selection.random_alpha(len(scores), self.alpha, rng)


def test_the_loop_gives_the_errors_of_the_learner_that_acted_and_how_episodes_ended(tmp_path):
    """Past errors are those of the learner that drove each roll-out (its recorded actions
    against the labels), not of a later, refitted one; the episode ends are the recorded ones;
    the action change is that of the last two checkpoints."""
    from dadagger.config import NetConfig, ScoringConfig
    from dadagger.learner.model import Learner

    SEEN.clear()
    cfg = tiny(method="tests.test_rules:Recorder", iterations=3, record_rollouts=True)
    run(cfg, tmp_path, progress=False)
    recs = {i: dict(np.load(tmp_path / "rollouts" / f"iter_{i:04d}.npz")) for i in (1, 2, 3)}
    learner = Learner(cfg.part(NetConfig), cfg.part(ScoringConfig), *_spaces(cfg))

    def actions_of(iteration, obs):
        weights = torch.load(tmp_path / "checkpoints" / f"iter_{iteration:04d}.pt")
        learner.net.load_state_dict(weights)
        return learner.mean_actions(obs)

    for i, past, change, ends in SEEN:
        last = np.cumsum(recs[i]["lengths"]) - 1
        assert ends.terminated.tolist() == recs[i]["terminated"][last].tolist()
        assert ends.truncated.tolist() == recs[i]["truncated"][last].tolist()
        np.testing.assert_array_equal(ends.success, recs[i]["successes"])
        if i == 1:
            assert len(past.errors) == 0 and len(change) == 0
            continue
        queried = [recs[j]["queried"] for j in range(1, i)]
        acted = np.concatenate([recs[j]["actions"][q] for j, q in enumerate(queried, 1)])
        labels = np.concatenate([recs[j]["expert_action"][q] for j, q in enumerate(queried, 1)])
        obs = np.concatenate([recs[j]["obs"][q] for j, q in enumerate(queried, 1)])
        honest = learner.coding.error(acted, labels)  # act: mean, so the recorded actions
        np.testing.assert_allclose(past.errors, honest, rtol=1e-5, atol=1e-7)
        assert past.iteration.tolist() == [j for j, q in enumerate(queried, 1) for _ in q[q]]
        refitted = learner.coding.error(actions_of(3, obs), labels)  # the last learner's
        assert not np.allclose(past.errors, refitted)
        now, before = (actions_of(j, recs[i]["obs"]) for j in (i - 1, i - 2))
        np.testing.assert_allclose(change, learner.coding.error(now, before), rtol=1e-6)
    assert [s[0] for s in SEEN] == [1, 2, 3]


def _spaces(cfg):
    from dadagger.envs import make_env

    env = make_env(cfg.env)
    spaces = env.observation_space, env.action_space
    env.close()
    return spaces


@pytest.mark.parametrize("method", ["predicted-error", "action-change"])
def test_a_resumed_run_of_a_rule_that_reads_past_learners_equals_an_uninterrupted_one(
    tmp_path, method
):
    """A resumed process rebuilds the past learners from their checkpoints."""
    whole = run(tiny(method=method, iterations=3), tmp_path / "whole", progress=False)
    run(tiny(method=method, iterations=1), tmp_path / "parts", progress=False)
    parts = run(tiny(method=method, iterations=3), tmp_path / "parts", resume=True, progress=False)
    from dadagger.storage.data import DatasetStore

    stores = (DatasetStore(tmp_path / name / "dataset") for name in ("whole", "parts"))
    assert columns_sha(next(stores)) == columns_sha(next(stores))
    assert [r["queries"] for r in whole.metrics] == [r["queries"] for r in parts.metrics]
