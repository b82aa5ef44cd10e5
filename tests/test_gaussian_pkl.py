"""Tests for the GaussianPolicy pickle loader: forward pass, pickle dialects, refusals, errors."""

from __future__ import annotations

import io
import itertools
import os
import pickle
import shlex
import struct
from pathlib import Path

import numpy as np
import pytest

from dadagger.errors import UserError
from dadagger.experts.gaussian_pkl import load_gaussian_pkl

OBS_DIM, HIDDEN, ACTION_DIM = 5, (7, 6), 3


def affine(rng: np.random.Generator, n_in: int, n_out: int) -> dict:
    return {"AffineLayer": {"W": rng.normal(size=(n_in, n_out)), "b": rng.normal(size=(1, n_out))}}


def make_policy(nonlin: str, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=(1, OBS_DIM))
    meansq = mean**2 + rng.uniform(0.5, 2.0, size=(1, OBS_DIM))
    widths = (OBS_DIM, *HIDDEN)
    layers = {
        f"layer_{i}": affine(rng, a, b) for i, (a, b) in enumerate(itertools.pairwise(widths))
    }
    return {
        "nonlin_type": nonlin,
        "GaussianPolicy": {
            "obsnorm": {"Standardizer": {"mean_1_D": mean, "meansq_1_D": meansq}},
            "hidden": {"FeedforwardNet": layers},
            "out": affine(rng, HIDDEN[-1], ACTION_DIM),
            "logstdevs_1_Da": np.full((1, ACTION_DIM), -1.0),
        },
    }


def reference_actions(tree: dict, obs: np.ndarray) -> np.ndarray:
    """The hw1 ``load_policy`` forward pass, written out in numpy."""
    params = tree["GaussianPolicy"]
    norm = params["obsnorm"]["Standardizer"]
    std = np.sqrt(np.maximum(0, norm["meansq_1_D"] - np.square(norm["mean_1_D"])))
    h = (obs - norm["mean_1_D"]) / (std + 1e-6)
    leak = 0.01
    layers = params["hidden"]["FeedforwardNet"]
    for name in sorted(layers, key=lambda n: int(n.split("_")[1])):
        z = h @ layers[name]["AffineLayer"]["W"] + layers[name]["AffineLayer"]["b"]
        if tree["nonlin_type"] == "tanh":
            h = np.tanh(z)
        else:  # hw1's tf_util.lrelu
            h = 0.5 * (1 + leak) * z + 0.5 * (1 - leak) * np.abs(z)
    return h @ params["out"]["AffineLayer"]["W"] + params["out"]["AffineLayer"]["b"]


def write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("nonlin", ["tanh", "lrelu"])
@pytest.mark.parametrize("protocol", [2, pickle.DEFAULT_PROTOCOL, pickle.HIGHEST_PROTOCOL])
def test_actions_match_reference_forward_pass(tmp_path, nonlin, protocol):
    tree = make_policy(nonlin)
    path = write(tmp_path / "expert.pkl", pickle.dumps(tree, protocol=protocol))
    expert = load_gaussian_pkl(path)
    obs = np.random.default_rng(1).normal(scale=3.0, size=(11, OBS_DIM))
    actions = expert(obs)
    assert expert.uses_privileged is False
    assert (expert.obs_dim, expert.action_dim) == (OBS_DIM, ACTION_DIM)
    assert actions.shape == (11, ACTION_DIM) and actions.dtype == np.float32
    np.testing.assert_allclose(actions, reference_actions(tree, obs), rtol=1e-5, atol=1e-5)
    assert expert(np.empty((0, OBS_DIM))).shape == (0, ACTION_DIM)


def test_layers_applied_in_index_order_not_name_order(tmp_path):
    tree = make_policy("tanh")
    rng = np.random.default_rng(2)
    layers = tree["GaussianPolicy"]["hidden"]["FeedforwardNet"]
    for i in range(2, 11):  # layer_10 must follow layer_9, though "layer_10" < "layer_2" as text
        layers[f"layer_{i}"] = affine(rng, 6, 6)
    expert = load_gaussian_pkl(write(tmp_path / "deep.pkl", pickle.dumps(tree)))
    obs = rng.normal(size=(4, OBS_DIM))
    np.testing.assert_allclose(expert(obs), reference_actions(tree, obs), rtol=1e-5, atol=1e-5)


def test_numpy1_module_paths_load(tmp_path):
    tree = make_policy("lrelu")
    data = pickle.dumps(tree, protocol=2).replace(b"numpy._core.", b"numpy.core.")
    assert b"numpy.core.multiarray\n_reconstruct" in data
    obs = np.ones((2, OBS_DIM))
    expert = load_gaussian_pkl(write(tmp_path / "np1.pkl", data))
    np.testing.assert_allclose(expert(obs), reference_actions(tree, obs), rtol=1e-5, atol=1e-5)


class _Py2StylePickler(pickle._Pickler):
    """Writes str and bytes as Python 2 ``str`` (BINSTRING), as a Python 2 pickle.dump did."""

    dispatch = pickle._Pickler.dispatch.copy()

    def save_py2_str(self, obj: str | bytes) -> None:
        data = obj.encode("latin1") if isinstance(obj, str) else obj
        if len(data) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(data)]) + data)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(data)) + data)
        self.memoize(obj)

    dispatch[str] = save_py2_str
    dispatch[bytes] = save_py2_str


def test_python2_style_pickle_loads(tmp_path):
    tree = make_policy("tanh", seed=3)
    buffer = io.BytesIO()
    _Py2StylePickler(buffer, protocol=2).dump(tree)
    data = buffer.getvalue().replace(b"numpy._core.", b"numpy.core.")
    assert b"_codecs" not in data  # array bytes are py2 str, not codecs.encode(...) calls
    obs = np.random.default_rng(4).normal(size=(3, OBS_DIM))
    expert = load_gaussian_pkl(write(tmp_path / "py2.pkl", data))
    np.testing.assert_allclose(expert(obs), reference_actions(tree, obs), rtol=1e-5, atol=1e-5)


class _Exploit:
    def __init__(self, call, arg) -> None:
        self.call, self.arg = call, arg

    def __reduce__(self):
        return self.call, (self.arg,)


def _malicious(marker: Path, protocol: int) -> bytes:
    tree = make_policy("tanh")
    tree["GaussianPolicy"]["payload"] = _Exploit(os.system, f"touch {shlex.quote(str(marker))}")
    return pickle.dumps(tree, protocol=protocol)


def test_exploit_payload_is_real_under_plain_pickle(tmp_path):
    marker = tmp_path / "pwned"
    pickle.loads(_malicious(marker, protocol=2))  # the control: an ordinary unpickler runs it
    assert marker.exists()


@pytest.mark.parametrize("protocol", [0, 2, pickle.HIGHEST_PROTOCOL])
def test_refuses_os_system_payload(tmp_path, protocol):
    marker = tmp_path / "pwned"
    path = write(tmp_path / "evil.pkl", _malicious(marker, protocol))
    with pytest.raises(UserError, match=r"evil\.pkl.*refused.*(posix|os)\.system"):
        load_gaussian_pkl(path)
    assert not marker.exists()


@pytest.mark.parametrize(("call", "arg"), [(eval, "1"), (np.load, "x.npy"), (getattr, "x")])
def test_refuses_other_globals(tmp_path, call, arg):
    path = write(tmp_path / "evil.pkl", pickle.dumps({"x": _Exploit(call, arg)}, protocol=2))
    with pytest.raises(UserError, match=f"refused.*{call.__name__}"):
        load_gaussian_pkl(path)


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match=r"nope\.pkl: no such expert file"):
        load_gaussian_pkl(tmp_path / "nope.pkl")


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"this is not a pickle at all",
        np.random.default_rng(0).bytes(64),
        pickle.dumps(make_policy("tanh"))[:-40],
    ],
    ids=["empty", "text", "random", "truncated"],
)
def test_garbage_bytes(tmp_path, data):
    with pytest.raises(UserError, match=r"junk\.pkl: not a readable pickle|junk\.pkl: refused"):
        load_gaussian_pkl(write(tmp_path / "junk.pkl", data))


def _break(tree: dict, how: str) -> object:
    params = tree["GaussianPolicy"]
    if how == "list":
        return [tree]
    if how == "no_policy":
        del tree["GaussianPolicy"]
    elif how == "no_obsnorm":
        del params["obsnorm"]
    elif how == "no_affine":
        params["out"] = {"Linear": params["out"]["AffineLayer"]}
    elif how == "bad_layer_name":
        params["hidden"]["FeedforwardNet"]["dense"] = params["hidden"]["FeedforwardNet"]["layer_0"]
    elif how == "shape_mismatch":
        params["out"]["AffineLayer"]["W"] = np.zeros((HIDDEN[-1] + 1, ACTION_DIM))
    elif how == "not_an_array":
        params["obsnorm"]["Standardizer"]["mean_1_D"] = "zeros"
    return tree


@pytest.mark.parametrize(
    ("how", "message"),
    [
        ("list", "top-level dict lacks 'nonlin_type'"),
        ("no_policy", "lacks 'GaussianPolicy'"),
        ("no_obsnorm", "lacks 'obsnorm'"),
        ("no_affine", "out lacks 'AffineLayer'"),
        ("bad_layer_name", "unexpected entry 'dense'"),
        ("shape_mismatch", "do not fit an input of width 6"),
        ("not_an_array", "mean_1_D must be a numeric numpy array"),
    ],
)
def test_wrong_structure(tmp_path, how, message):
    path = write(tmp_path / "odd.pkl", pickle.dumps(_break(make_policy("tanh"), how)))
    with pytest.raises(UserError, match=message):
        load_gaussian_pkl(path)


def test_unknown_nonlin(tmp_path):
    tree = make_policy("tanh")
    tree["nonlin_type"] = "relu"
    with pytest.raises(UserError, match="unknown nonlin_type 'relu'"):
        load_gaussian_pkl(write(tmp_path / "relu.pkl", pickle.dumps(tree)))


def test_zero_variance_feature_clamps_std(tmp_path):
    tree = make_policy("tanh")
    norm = tree["GaussianPolicy"]["obsnorm"]["Standardizer"]
    norm["meansq_1_D"][0, 0] = norm["mean_1_D"][0, 0] ** 2 - 1e-12  # rounding: "negative variance"
    expert = load_gaussian_pkl(write(tmp_path / "flat.pkl", pickle.dumps(tree)))
    assert expert.obs_std[0] == 0.0
    obs = np.repeat(norm["mean_1_D"], 3, axis=0)
    np.testing.assert_allclose(expert(obs), reference_actions(tree, obs), rtol=1e-5, atol=1e-5)
