"""Every built-in expert reaches the return committed for it under results/ (the learning tier).

Each reference is a committed `dadagger expert eval --json` file; the test reruns that evaluation
(same env, env settings, episodes and reset seeds) and asks for at least the committed mean
return less 3 standard errors over its episodes (on the recording machine the two are equal; on
another, a MuJoCo episode may round into another gait), and at most one episode in ten fewer
successes where the env reports success. A new built-in expert needs its reference here.
"""

import json
import math
from pathlib import Path

import pytest

from dadagger.algorithm.evaluation import evaluate_expert
from dadagger.experts import BUILTINS

pytestmark = pytest.mark.learning
RESULTS = Path(__file__).parent.parent / "results"
REFERENCES = {
    "point-mass": "toy-experts/point-mass.json",
    "chain": "toy-experts/chain.json",
    "corridor": "toy-experts/corridor.json",
    "pixel-point": "toy-experts/pixel-point.json",
    "car-racing-pid": "car-racing-expert/preset-env.json",  # the presets' action repeat
    "half-cheetah-sac": "half-cheetah-expert/eval.json",
    "hopper-sac": "hopper-expert/eval.json",
}


def test_every_built_in_expert_has_a_committed_reference():
    assert set(REFERENCES) == set(BUILTINS)
    for name, path in REFERENCES.items():
        assert json.loads((RESULTS / path).read_text())["expert"] == name


@pytest.mark.parametrize("name", list(REFERENCES))
def test_the_expert_reaches_its_committed_return(name):
    ref = json.loads((RESULTS / REFERENCES[name]).read_text())
    got = evaluate_expert(
        ref["env"],
        name,
        episodes=ref["episodes"],
        seed=ref["seed"],
        num_envs=5,
        env_kwargs=ref["env_kwargs"],
    )
    floor = ref["return_mean"] - 3 * ref["return_std"] / math.sqrt(ref["episodes"]) - 1e-9
    assert got["return_mean"] >= floor, (got["return_mean"], ref["return_mean"], floor)
    if ref["success_rate"] is not None:
        assert got["success_rate"] >= ref["success_rate"] - 0.1, got["success_rate"]
