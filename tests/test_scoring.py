import math

import gymnasium as gym
import numpy as np
import torch

from dadagger.algorithm import scoring
from dadagger.config import RunConfig
from dadagger.learner.model import Learner
from tests.conftest import learner_of


def test_variance_sums_over_action_dims():
    values = torch.tensor([[[0.0, 1.0]], [[2.0, 3.0]]])  # M=2, N=1, D=2
    assert torch.allclose(scoring.variance(values), torch.tensor([2.0]))


def test_vote_entropy():
    logits = torch.zeros(4, 1, 1, 3)
    logits[0, 0, 0, 0] = logits[1, 0, 0, 0] = 1  # two votes for class 0
    logits[2, 0, 0, 1] = logits[3, 0, 0, 1] = 1  # two for class 1
    assert math.isclose(float(scoring.vote_entropy(logits)), math.log(2), rel_tol=1e-6)
    same = torch.zeros(4, 1, 1, 3)
    same[..., 2] = 1
    assert float(scoring.vote_entropy(same)) == 0.0
    assert float(scoring.vote_variance(logits)) == 0.25


def _learner(**kw) -> Learner:
    cfg = RunConfig(**({"hidden": [32, 32], "members": 8} | kw))
    obs = gym.spaces.Box(-1, 1, (3,), np.float32)
    return learner_of(cfg, obs, gym.spaces.Box(-1, 1, (2,), np.float32))


def test_dropout_scores_positive_and_zero_without_dropout():
    obs = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32)
    assert (_learner(dropout=0.3).scores(obs) > 0).all()
    assert (_learner(dropout=0.0, method="random").scores(obs) == 0).all()


def test_identical_ensemble_members_score_zero():
    learner = _learner(uncertainty="ensemble", dropout=0.0)
    with torch.no_grad():
        for p in learner.net.parameters():
            p.copy_(p[:1].expand_as(p))
    obs = np.random.default_rng(0).normal(size=(20, 3)).astype(np.float32)
    assert np.allclose(learner.scores(obs), 0.0)
    assert (
        _learner(uncertainty="ensemble", dropout=0.0).scores(obs) > 0
    ).all()  # separately initialised


def test_classification_scores_are_vote_entropies():
    cfg = RunConfig(head="classification", bins=5, hidden=[16], dropout=0.5, members=6)
    learner = learner_of(
        cfg, gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Box(-1, 1, (1,), np.float32)
    )
    scores = learner.scores(np.random.default_rng(0).normal(size=(30, 3)).astype(np.float32))
    assert (scores >= 0).all() and (scores <= math.log(5) + 1e-6).all() and scores.max() > 0
