"""Load a classic "GaussianPolicy" pickle (CS294-112 hw1-style experts) as a numpy expert.

The file is read by an unpickler that can rebuild numpy arrays and plain containers only.
"""

from __future__ import annotations

import codecs
import collections
import importlib
import pickle
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dadagger.errors import UserError

_STD_EPS = 1e-6
_LRELU_SLOPE = 0.01
_LAYER_NAME = re.compile(r"layer_(\d+)")


def _numpy_core(submodule: str, name: str) -> Callable[[], Any]:
    # numpy 2 pickles name numpy._core, numpy 1.x (and Python 2) pickles name numpy.core; resolve
    # either to the installed numpy without importing the deprecated numpy.core shim of numpy 2.
    def get() -> Any:
        try:
            module = importlib.import_module(f"numpy._core.{submodule}")
        except ImportError:
            module = importlib.import_module(f"numpy.core.{submodule}")
        return getattr(module, name)

    return get


def _plain(obj: Any) -> Callable[[], Any]:
    return lambda: obj


# Every global a pickle of numpy arrays, numpy scalars and plain containers refers to, found by
# recording find_class for protocols 0-5 under numpy 2 (numpy 1.x spells numpy._core numpy.core):
# _reconstruct + ndarray + dtype rebuild an array (protocols 0-4), _frombuffer does (protocol 5),
# scalar rebuilds a numpy scalar, _codecs.encode turns the text of a bytes object back into bytes
# (Python 3 pickles of protocol < 3), set/frozenset/OrderedDict are containers without an opcode.
# None of them runs code chosen by the file, and numpy refuses object-dtype scalars from raw bytes.
_ALLOWED: dict[tuple[str, str], Callable[[], Any]] = {
    ("numpy", "ndarray"): _plain(np.ndarray),
    ("numpy", "dtype"): _plain(np.dtype),
    ("_codecs", "encode"): _plain(codecs.encode),  # codecs.encode is _codecs.encode
    ("collections", "OrderedDict"): _plain(collections.OrderedDict),
}
for _core in ("numpy.core", "numpy._core"):
    _ALLOWED[(f"{_core}.multiarray", "_reconstruct")] = _numpy_core("multiarray", "_reconstruct")
    _ALLOWED[(f"{_core}.multiarray", "scalar")] = _numpy_core("multiarray", "scalar")
    _ALLOWED[(f"{_core}.numeric", "_frombuffer")] = _numpy_core("numeric", "_frombuffer")
for _builtins in ("builtins", "__builtin__"):  # __builtin__: Python 2 and protocol < 3
    _ALLOWED[(_builtins, "set")] = _plain(set)
    _ALLOWED[(_builtins, "frozenset")] = _plain(frozenset)


class _ArraysOnlyUnpickler(pickle.Unpickler):
    """An unpickler whose ``find_class`` resolves only the globals in ``_ALLOWED``."""

    def __init__(self, file: Any, path: Path) -> None:
        # latin1: Python 2 pickles store array bytes as str; numpy reads them back this way.
        super().__init__(file, encoding="latin1")
        self.path = path

    def find_class(self, module: str, name: str) -> Any:
        get = _ALLOWED.get((module, name))
        if get is None:
            raise UserError(
                f"{self.path}: refused to load: the pickle asks for the global {module}.{name}, "
                "and a GaussianPolicy file needs only numpy arrays and plain containers"
            )
        return get()


def _unpickle(path: Path) -> Any:
    if not path.is_file():
        raise UserError(f"{path}: no such expert file")
    try:
        with path.open("rb") as f:
            return _ArraysOnlyUnpickler(f, path).load()
    except UserError:
        raise
    except Exception as exc:  # a corrupt or foreign file can fail in many ways inside pickle
        raise UserError(f"{path}: not a readable pickle ({type(exc).__name__}: {exc})") from None


class GaussianPolicyExpert:
    """A GaussianPolicy's mean action: standardise, ``nonlin(h @ W + b)`` per layer, affine out.

    Maths in float64; ``expert(obs)`` maps ``(N, obs_dim)`` to ``(N, action_dim)`` float32.
    """

    uses_privileged = False

    def __init__(
        self,
        *,
        obs_mean: np.ndarray,
        obs_std: np.ndarray,
        hidden: list[tuple[np.ndarray, np.ndarray]],
        out: tuple[np.ndarray, np.ndarray],
        nonlin: str,
        logstdevs: np.ndarray | None = None,
    ) -> None:
        if nonlin not in ("tanh", "lrelu"):
            raise ValueError(f"nonlin must be 'tanh' or 'lrelu', got {nonlin!r}")
        self.obs_mean, self.obs_std = obs_mean, obs_std
        self.hidden, self.out, self.nonlin = hidden, out, nonlin
        self.logstdevs = logstdevs
        self.obs_dim = int(obs_mean.shape[0])
        self.action_dim = int(out[0].shape[1])

    def _activation(self, x: np.ndarray) -> np.ndarray:
        if self.nonlin == "tanh":
            return np.tanh(x)
        return np.where(x > 0, x, _LRELU_SLOPE * x)

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        obs = np.asarray(inputs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"expected observations of shape (N, {self.obs_dim}), got {obs.shape}")
        h = (obs - self.obs_mean) / (self.obs_std + _STD_EPS)
        for w, b in self.hidden:
            h = self._activation(h @ w + b)
        w, b = self.out
        return (h @ w + b).astype(np.float32)


def _field(tree: Any, key: str, where: str, path: Path) -> Any:
    if not isinstance(tree, dict) or key not in tree:
        found = sorted(map(str, tree)) if isinstance(tree, dict) else type(tree).__name__
        raise UserError(f"{path}: not a GaussianPolicy file: {where} lacks {key!r} (found {found})")
    return tree[key]


def _array(value: Any, where: str, path: Path) -> np.ndarray:
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "biuf":
        found = type(value).__name__
        raise UserError(f"{path}: {where} must be a numeric numpy array, got {found}")
    return value.astype(np.float64)


def _row(value: Any, where: str, path: Path) -> np.ndarray:
    """A ``(1, D)`` or ``(D,)`` array as ``(D,)``."""
    arr = _array(value, where, path)
    if arr.ndim not in (1, 2) or (arr.ndim == 2 and arr.shape[0] != 1):
        raise UserError(f"{path}: {where} must have shape (1, D), got {arr.shape}")
    return arr.reshape(-1)


def _affine(layer: Any, where: str, in_dim: int, path: Path) -> tuple[np.ndarray, np.ndarray]:
    params = _field(layer, "AffineLayer", where, path)
    w = _array(_field(params, "W", f"{where}/AffineLayer", path), f"{where}/W", path)
    b = _row(_field(params, "b", f"{where}/AffineLayer", path), f"{where}/b", path)
    if w.ndim != 2 or w.shape[0] != in_dim or b.shape != (w.shape[1],):
        raise UserError(
            f"{path}: {where}: W {w.shape} and b {b.shape} do not fit an input of width {in_dim} "
            "(expected W (in, out), b (1, out))"
        )
    return w, b


def _hidden_layers(net: Any, in_dim: int, path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    if not isinstance(net, dict):
        raise UserError(f"{path}: hidden/FeedforwardNet must be a dict of layer_<i> entries")
    indexed = []
    for name in net:
        match = _LAYER_NAME.fullmatch(str(name))
        if match is None:
            raise UserError(f"{path}: hidden/FeedforwardNet: unexpected entry {name!r}")
        indexed.append((int(match.group(1)), name))
    layers = []
    for _, name in sorted(indexed):  # by index: layer_10 comes after layer_9
        w, b = _affine(net[name], f"hidden/{name}", in_dim, path)
        layers.append((w, b))
        in_dim = w.shape[1]
    return layers


def _expert_from_tree(tree: Any, path: Path) -> GaussianPolicyExpert:
    nonlin = _field(tree, "nonlin_type", "the top-level dict", path)
    if not isinstance(nonlin, str) or nonlin not in ("tanh", "lrelu"):
        raise UserError(f"{path}: unknown nonlin_type {nonlin!r} (expected 'tanh' or 'lrelu')")
    policy = _field(tree, "GaussianPolicy", "the top-level dict", path)
    obsnorm = _field(policy, "obsnorm", "GaussianPolicy", path)
    norm = _field(obsnorm, "Standardizer", "obsnorm", path)
    mean = _row(_field(norm, "mean_1_D", "Standardizer", path), "mean_1_D", path)
    meansq = _row(_field(norm, "meansq_1_D", "Standardizer", path), "meansq_1_D", path)
    if meansq.shape != mean.shape:
        raise UserError(f"{path}: meansq_1_D {meansq.shape} and mean_1_D {mean.shape} differ")
    net = _field(_field(policy, "hidden", "GaussianPolicy", path), "FeedforwardNet", "hidden", path)
    hidden = _hidden_layers(net, mean.shape[0], path)
    width = hidden[-1][0].shape[1] if hidden else mean.shape[0]
    out = _affine(_field(policy, "out", "GaussianPolicy", path), "out", width, path)
    logstd = policy.get("logstdevs_1_Da")
    return GaussianPolicyExpert(
        obs_mean=mean,
        obs_std=np.sqrt(np.maximum(meansq - mean**2, 0.0)),
        hidden=hidden,
        out=out,
        nonlin=nonlin,
        logstdevs=None if logstd is None else _row(logstd, "logstdevs_1_Da", path),
    )


def load_gaussian_pkl(path: str | Path) -> GaussianPolicyExpert:
    """Read a GaussianPolicy pickle without running code from it; the expert acts with the mean.

    Usage (with a policy file; tests/test_gaussian_pkl.py runs it on files it writes)::

        expert = load_gaussian_pkl("experts/HalfCheetah-v2.pkl")
        expert(np.zeros((4, expert.obs_dim))).shape  # (4, 6)
    """
    path = Path(path)
    return _expert_from_tree(_unpickle(path), path)
