"""The committed experts reach the levels the experiments assume (slow: minutes)."""

import pytest

from dadagger.evaluation import evaluate_expert


@pytest.mark.slow
def test_half_cheetah_sac_reaches_6000():
    report = evaluate_expert(
        "HalfCheetah-v5", "half-cheetah-sac", episodes=10, seed=1000, num_envs=5
    )
    assert report["return_mean"] >= 6000, report


@pytest.mark.slow
def test_hopper_sac_reaches_2500():
    report = evaluate_expert("Hopper-v5", "hopper-sac", episodes=10, seed=1000, num_envs=5)
    assert report["return_mean"] >= 2500, report
