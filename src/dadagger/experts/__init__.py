"""Experts by name or spec, behind one counting, validating wrapper: the only query counter.

Specs: a built-in name (``dadagger expert list``), ``package.module:attr``,
``path/to/file.py:attr``, ``sb3:PATH.zip`` or ``gaussian-pkl:PATH``. An attribute that follows
the :class:`~dadagger.experts.base.Expert` protocol is used as is (a class is instantiated with
no arguments); a plain function of one observation returning one action is wrapped.
"""

from __future__ import annotations

import importlib
import importlib.util
import threading
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

from dadagger.errors import UserError
from dadagger.experts.base import Expert, FunctionExpert


def _toy(name: str, privileged: bool = False) -> Callable[[], Expert]:
    def build() -> Expert:
        from dadagger.envs import toy
        return FunctionExpert(getattr(toy, name), uses_privileged=privileged)
    return build


def _car_racing_pid() -> Expert:
    from dadagger.experts.car_racing_pid import CarRacingPID
    return CarRacingPID()


def _half_cheetah_sac() -> Expert:
    from dadagger.experts.sac import ActorExpert
    return ActorExpert.from_file(Path(__file__).parent / "weights" / "half_cheetah_sac.pt")


BUILTINS: dict[str, tuple[Callable[[], Expert], str]] = {
    "point-mass": (_toy("point_mass_expert"), "proportional controller for dadagger/PointMass-v0"),
    "chain": (_toy("chain_expert"), "walks to the target in dadagger/Chain-v0"),
    "pixel-point": (_toy("pixel_point_expert", True), "privileged centring controller for dadagger/PixelPoint-v0"),
    "car-racing-pid": (_car_racing_pid, "privileged pure-pursuit steering on the true pose for dadagger/CarRacing-v0"),
    "half-cheetah-sac": (_half_cheetah_sac, "SAC actor trained by this project for HalfCheetah-v5"),
}


def load_expert(spec: str) -> Expert:
    """Resolve an expert spec to an object following the Expert protocol."""
    if spec in BUILTINS:
        return BUILTINS[spec][0]()
    kind, sep, rest = spec.partition(":")
    if kind == "sb3" and sep:
        from dadagger.experts.sb3_expert import load_sb3
        return load_sb3(rest)
    if kind == "gaussian-pkl" and sep:
        from dadagger.experts.gaussian_pkl import load_gaussian_pkl
        return load_gaussian_pkl(rest)
    if not sep:
        raise UserError(f"--expert {spec!r}: not a built-in ({', '.join(BUILTINS)}) "
                        "and not of the form module:attr, file.py:attr, sb3:PATH or gaussian-pkl:PATH")
    return _as_expert(_import_attr(spec, kind, rest), spec)


def _import_attr(spec: str, where: str, attr: str) -> object:
    try:
        if where.endswith(".py"):
            if not Path(where).is_file():
                raise UserError(f"--expert {spec!r}: file {where} not found")
            mod_spec = importlib.util.spec_from_file_location(Path(where).stem, where)
            module = importlib.util.module_from_spec(mod_spec)
            mod_spec.loader.exec_module(module)
        else:
            module = importlib.import_module(where)
    except UserError:
        raise
    except Exception as exc:  # the user's module failed to import: say so, no traceback
        raise UserError(f"--expert {spec!r}: cannot import {where}: {type(exc).__name__}: {exc}") from None
    if not hasattr(module, attr):
        raise UserError(f"--expert {spec!r}: {where} has no attribute {attr!r}")
    return getattr(module, attr)


def _as_expert(obj: object, spec: str) -> Expert:
    if isinstance(obj, type):
        obj = obj()
    if hasattr(obj, "uses_privileged") and callable(obj) and not _is_function(obj):
        return obj  # type: ignore[return-value]
    if callable(obj):
        return FunctionExpert(obj, uses_privileged=bool(getattr(obj, "uses_privileged", False)))
    raise UserError(f"--expert {spec!r}: {type(obj).__name__} is not callable")


def _is_function(obj: object) -> bool:
    return type(obj).__name__ in ("function", "builtin_function_or_method")


class CountingExpert:
    """Asks the expert, checks every answer, and counts queries (the count that is reported)."""

    def __init__(self, expert: Expert, action_space: gym.spaces.Space, *, spec: str, timeout: float) -> None:
        self.expert, self.space, self.spec, self.timeout = expert, action_space, spec, timeout
        self.uses_privileged = bool(getattr(expert, "uses_privileged", False))
        self.n_queries = 0

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        n = len(inputs)
        if n == 0:
            return np.empty((0, *self.space.shape), dtype=self.space.dtype)
        actions = self._ask(inputs)
        self.n_queries += n
        return actions

    def _ask(self, inputs: np.ndarray) -> np.ndarray:
        result: dict[str, object] = {}

        def target() -> None:
            try:
                result["value"] = self.expert(inputs)
            except BaseException as exc:  # noqa: BLE001 (reported below, with the expert's name)
                result["error"] = exc

        thread = threading.Thread(target=target, daemon=True)
        thread.start()
        thread.join(self.timeout)
        if thread.is_alive():
            raise UserError(f"--expert {self.spec}: no answer within {self.timeout:g} s (expert_timeout)")
        if "error" in result:
            exc = result["error"]
            raise UserError(f"--expert {self.spec}: raised {type(exc).__name__}: {exc}")
        return self._check(np.asarray(result["value"]), len(inputs))

    def _check(self, actions: np.ndarray, n: int) -> np.ndarray:
        shape = self.space.shape
        if actions.size != n * int(np.prod(shape)):
            raise UserError(f"--expert {self.spec}: returned actions of shape {actions.shape} for {n} "
                            f"inputs; expected {(n, *shape)}")
        actions = actions.reshape(n, *shape)
        if isinstance(self.space, gym.spaces.Discrete):
            if not np.issubdtype(actions.dtype, np.integer) and not np.all(np.mod(actions, 1) == 0):
                raise UserError(f"--expert {self.spec}: returned non-integer actions for a Discrete space")
            actions = actions.astype(np.int64)
            if not all(self.space.contains(a) for a in actions):
                raise UserError(f"--expert {self.spec}: returned an action outside {self.space}")
            return actions
        if not np.all(np.isfinite(actions)):
            bad = int(np.flatnonzero(~np.isfinite(actions).reshape(n, -1).all(axis=1))[0])
            raise UserError(f"--expert {self.spec}: returned a NaN or infinite action (input {bad} of {n})")
        return actions.astype(self.space.dtype)
