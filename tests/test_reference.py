"""The one-file reference (examples/reference_dadagger.py) and the library's loop, at the same
settings and seed, buy the same labels and reach the same returns, bit for bit."""

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from dadagger import RunConfig, run
from dadagger.storage.data import DatasetStore

REFERENCE = Path(__file__).parent.parent / "examples" / "reference_dadagger.py"


def _reference():
    spec = importlib.util.spec_from_file_location("reference_dadagger", REFERENCE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("seed", "alpha", "method"), [(0, 0.2, "dadagger"), (3, 1.0, "dagger")])
def test_the_reference_buys_the_same_labels_and_reaches_the_same_return(
    tmp_path, seed, alpha, method
):
    """DADAgger, and DAgger: alpha=1 of the reference is the library's dagger rule."""
    ref = _reference()
    args = ref.Args(seed=seed, alpha=alpha)
    mine = ref.dadagger(args)
    same = {f.name: getattr(args, f.name) for f in dataclasses.fields(args)}
    cfg = RunConfig(
        **{**same, "hidden": list(args.hidden)},
        env="dadagger/PointMass-v0",
        expert="point-mass",
        method=method,
        num_envs=1,
        device="cpu",
        activation="tanh",  # the reference's recipe: a tanh MLP at a constant learning rate
        lr_schedule="constant",
    )
    result = run(cfg, tmp_path, progress=False)
    store = DatasetStore(tmp_path / "dataset.h5")
    assert [r["queries"] for r in result.metrics] == mine["queries"]
    assert np.array_equal(store["obs"], mine["obs"])  # the same states, in the same order
    assert np.array_equal(store["action"], mine["labels"])
    assert [r["eval_return_mean"] for r in result.metrics] == mine["returns"]
