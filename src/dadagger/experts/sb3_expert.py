"""A saved Stable-Baselines3 model (.zip) as an expert that labels with its deterministic action.

The algorithm is read from the zip's ``data`` JSON (or given as ``ALGO:PATH``); loads on CPU.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from dadagger.errors import UserError

ALGOS = ("SAC", "TD3", "PPO", "A2C", "DQN", "DDPG")

# Saved schedules are cloudpickled functions that often fail to load under another Python;
# predict() never uses them, so (like rl-baselines3-zoo) we replace them with constants.
_CUSTOM_OBJECTS = {
    "learning_rate": 0.0,
    "lr_schedule": lambda _: 0.0,
    "clip_range": lambda _: 0.0,
}


def _algo_class(name: str) -> Any:
    import stable_baselines3  # imported here: torch + SB3 take seconds and most runs need neither

    return getattr(stable_baselines3, name)


def _read_data(path: Path) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 zip, parsed as plain JSON (nothing in it is unpickled)."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
        raise UserError(f"{path}: not a Stable-Baselines3 model zip ({exc})") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: not a Stable-Baselines3 model zip (its data is not a mapping)")
    return data


def detect_algo(data: dict[str, Any]) -> str | None:
    """The algorithm that saved ``data``, from the module of its policy class; None if unknown."""
    policy_class = data.get("policy_class")
    module = policy_class.get("__module__", "") if isinstance(policy_class, dict) else ""
    if module.startswith("stable_baselines3.sac."):
        return "SAC"
    if module.startswith("stable_baselines3.dqn."):
        return "DQN"
    if module.startswith("stable_baselines3.td3."):
        # DDPG is TD3 with the policy delay and the target smoothing noise switched off.
        ddpg = data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0
        return "DDPG" if ddpg else "TD3"
    if module == "stable_baselines3.common.policies":  # the actor-critic policies of PPO and A2C
        return "PPO" if "clip_range" in data or "n_epochs" in data else "A2C"
    return None


def _parse_spec(spec: str | Path) -> tuple[str | None, Path]:
    """``ALGO:PATH`` -> (ALGO, PATH); a plain path -> (None, path)."""
    if isinstance(spec, str) and ":" in spec and not Path(spec).exists():
        algo, rest = spec.split(":", 1)
        if algo.upper() in ALGOS:
            return algo.upper(), Path(rest)
    return None, Path(spec)


def _resolve_file(path: Path) -> Path:
    if path.is_file():
        return path
    zipped = path.with_name(path.name + ".zip")  # SB3 itself appends .zip to a bare name
    if path.suffix != ".zip" and zipped.is_file():
        return zipped
    raise UserError(f"{path}: no such Stable-Baselines3 model file")


def _load_model(algo: str, path: Path) -> Any:
    return _algo_class(algo).load(path, device="cpu", custom_objects=_CUSTOM_OBJECTS)


def _load_any(path: Path) -> tuple[str, Any]:
    """Try each algorithm in turn, for zips whose policy class is a custom one.

    The first that loads wins, so an A2C zip reads as PPO and a DDPG one as TD3: their
    deterministic actions are the same.
    """
    failures = []
    for algo in ALGOS:
        try:
            return algo, _load_model(algo, path)
        except Exception as exc:  # SB3 fails in many ways when the algorithm does not match
            failures.append(f"{algo}: {type(exc).__name__}: {exc}")
    tried = ", ".join(ALGOS)
    raise UserError(f"{path}: none of the SB3 algorithms {tried} loads it: " + "; ".join(failures))


class SB3Expert:
    """``expert(obs)`` maps ``(N, *obs_shape)`` to ``model.predict(obs, deterministic=True)``."""

    uses_privileged = False

    def __init__(self, model: Any, *, algo: str) -> None:
        self.model, self.algo = model, algo
        self.observation_space = model.observation_space
        self.action_space = model.action_space
        self.obs_shape = tuple(self.observation_space.shape)
        self.action_shape = tuple(self.action_space.shape)

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        obs = np.asarray(inputs)
        if obs.shape[1:] != self.obs_shape:
            raise ValueError(f"expected observations (N, *{self.obs_shape}), got {obs.shape}")
        dtype = np.float32 if self.action_space.dtype.kind == "f" else self.action_space.dtype
        if len(obs) == 0:
            return np.empty((0, *self.action_shape), dtype=dtype)
        # predict() puts the policy in eval mode (dropout off, batch-norm running statistics):
        # right for an expert's label, wrong for MC-dropout scoring (see REFERENCE.md, Pitfalls).
        actions, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(actions, dtype=dtype)


def load_sb3(path: str | Path, *, algo: str | None = None) -> SB3Expert:
    """Load an SB3 model zip (``PATH`` or ``ALGO:PATH``; ALGO one of ``ALGOS``) on CPU.

    SB3 unpickles parts of the zip (its spaces and schedules) while loading, which can run code
    written into the file: load only zips you trust.

    Examples:
        >>> expert = load_sb3("SAC:experts/halfcheetah_sac.zip")  # doctest: +SKIP
        >>> expert(np.zeros((4, 17))).shape  # doctest: +SKIP
        (4, 6)
    """
    spec_algo, file = _parse_spec(path)
    algo = (algo or spec_algo or "").upper() or None
    if algo is not None and algo not in ALGOS:
        expected = ", ".join(ALGOS)
        raise UserError(f"{path}: unknown SB3 algorithm {algo!r} (expected one of {expected})")
    file = _resolve_file(file)
    data = _read_data(file)
    algo = algo or detect_algo(data)
    if algo is None:
        found, model = _load_any(file)
        return SB3Expert(model, algo=found)
    try:
        model = _load_model(algo, file)
    except Exception as exc:  # wrong ALGO, a model from a newer SB3, a corrupt policy.pth, ...
        reason = f"{type(exc).__name__}: {exc}"
        raise UserError(f"{file}: SB3 {algo} cannot load it ({reason})") from None
    return SB3Expert(model, algo=algo)
