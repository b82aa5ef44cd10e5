"""Experts by name or spec, and :class:`CheckedExpert`, through which the loop asks them.

Specs: a built-in name (``dadagger expert list``), ``package.module:attr``,
``path/to/file.py:attr``, ``sb3:PATH.zip``, ``gaussian-pkl:PATH`` or ``metaworld:TASK``
(Meta-World's scripted policy of that task). An attribute that follows the
:class:`~dadagger.experts.base.Expert` protocol is used as is (a class is instantiated with no
arguments); a plain function of one observation returning one action is wrapped.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

from dadagger.errors import UserError
from dadagger.experts.base import Expert, FunctionExpert
from dadagger.plugins import import_attr


def _toy(name: str, privileged: bool = False) -> Callable[[], Expert]:
    def build() -> Expert:
        from dadagger.envs import toy

        return FunctionExpert(getattr(toy, name), uses_privileged=privileged)

    return build


def _car_racing_pid() -> Expert:
    from dadagger.experts.car_racing_pid import CarRacingPID

    return CarRacingPID()


def _sac_actor(weights: str) -> Callable[[], Expert]:
    def build() -> Expert:
        from dadagger.experts.sac import ActorExpert

        return ActorExpert.from_file(Path(__file__).parent / "weights" / weights)

    return build


BUILTINS: dict[str, tuple[Callable[[], Expert], str]] = {
    "point-mass": (_toy("point_mass_expert"), "proportional controller for dadagger/PointMass-v0"),
    "chain": (_toy("chain_expert"), "walks to the target in dadagger/Chain-v0"),
    "corridor": (_toy("corridor_expert"), "pure pursuit round the corners of dadagger/Corridor-v0"),
    "pixel-point": (
        _toy("pixel_point_expert", True),
        "privileged centring controller for dadagger/PixelPoint-v0",
    ),
    "car-racing-pid": (
        _car_racing_pid,
        "privileged pure-pursuit steering on the true pose for dadagger/CarRacing-v0",
    ),
    "half-cheetah-sac": (
        _sac_actor("half_cheetah_sac.pt"),
        "SAC actor trained by this project for HalfCheetah-v5",
    ),
    "hopper-sac": (_sac_actor("hopper_sac.pt"), "SAC actor trained by this project for Hopper-v5"),
}


def open_expert(
    spec: str, *, timeout: float | None, threads: int = 1, trust_pickle: bool = False
) -> Expert:
    """The expert of ``spec``, ready to label. With a ``timeout`` it runs in a child process
    (:class:`~dadagger.experts.process.ExpertProcess`) that is killed when loading or one batch
    takes longer, or when this process dies; with None it is loaded here and has no limit.

    A ``module:attr`` or ``file.py:attr`` module is also imported here, before the child starts:
    it may register the environment the run makes."""
    if timeout is None:
        return load_expert(spec, trust_pickle=trust_pickle)
    if spec not in BUILTINS and spec.partition(":")[0] not in ("sb3", "gaussian-pkl", "metaworld"):
        load_expert_module(spec)
    from dadagger.experts.process import ExpertProcess  # here: `python -m` runs it in the child

    return ExpertProcess(spec, timeout=timeout, threads=threads, trust_pickle=trust_pickle)


def load_expert_module(spec: str) -> object:
    """The attribute a ``module:attr`` / ``file.py:attr`` spec names, its module imported (not
    called); the same errors as :func:`load_expert` for a spec of no known form."""
    kind, sep, _ = spec.partition(":")
    if kind == "remote" or not sep:
        return load_expert(spec)  # raises its message
    return import_attr(spec, "--expert")


def load_expert(spec: str, *, trust_pickle: bool = False) -> Expert:
    """Resolve an expert spec to an object following the Expert protocol, in this process
    (``trust_pickle``: an ``sb3:`` zip is loaded by SB3 itself, unpickling it)."""
    if spec in BUILTINS:
        return BUILTINS[spec][0]()
    kind, sep, rest = spec.partition(":")
    if (
        kind == "remote"
    ):  # the loop builds it (dadagger.interfaces.remote): it needs the run directory
        raise UserError(
            f"--expert {spec}: a person labels through `dadagger serve RUN_DIR` while "
            "`dadagger run --expert remote` waits; it is no expert outside such a run"
        )
    if kind == "sb3" and sep:
        from dadagger.experts.sb3_expert import load_sb3

        return load_sb3(rest, trust_pickle=trust_pickle)
    if kind == "gaussian-pkl" and sep:
        from dadagger.experts.gaussian_pkl import load_gaussian_pkl

        return load_gaussian_pkl(rest)
    if kind == "metaworld" and sep:
        from dadagger.experts.metaworld import MetaWorldScripted

        return MetaWorldScripted(rest)
    if not sep:
        raise UserError(
            f"--expert {spec!r}: not a built-in ({', '.join(BUILTINS)}) and not of the form "
            "module:attr, file.py:attr, sb3:PATH, gaussian-pkl:PATH or metaworld:TASK"
        )
    return _as_expert(import_attr(spec, "--expert"), spec)


def _as_expert(obj: object, spec: str) -> Expert:
    if isinstance(obj, type):
        obj = obj()
    if hasattr(obj, "uses_privileged") and callable(obj) and not _is_function(obj):
        return obj
    if callable(obj):
        return FunctionExpert(obj, uses_privileged=bool(getattr(obj, "uses_privileged", False)))
    raise UserError(f"--expert {spec!r}: {type(obj).__name__} is not callable")


def _is_function(obj: object) -> bool:
    return type(obj).__name__ in ("function", "builtin_function_or_method")


class CheckedExpert:
    """Asks the expert and checks every answer (its shape, finiteness, and the action space).

    It counts nothing: the reported ``queries`` are the dataset's rows of each iteration, which
    survive a crash and a resume (a count kept here would restart at 0 and include the
    ``diagnose_missed`` answers, which are counted apart).

    The expert is called as given: one from :func:`open_expert` with a timeout runs in a child
    process that enforces it; ``timeout`` here is only ever None (an in-process expert, such as
    the remote one, cannot be stopped, so it has no limit)."""

    def __init__(
        self,
        expert: Expert,
        action_space: gym.spaces.Space,
        *,
        spec: str,
        timeout: float | None = None,
    ) -> None:
        if timeout is not None:
            raise ValueError(
                "CheckedExpert cannot stop an expert in this process: give it "
                "open_expert(spec, timeout=...), which runs the expert in a child process"
            )
        if action_space.shape is None:
            raise ValueError(f"CheckedExpert needs an action space with a shape: {action_space}")
        self.expert, self.space, self.spec = expert, action_space, spec
        self.shape: tuple[int, ...] = action_space.shape
        self.uses_privileged = bool(getattr(expert, "uses_privileged", False))

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        if len(inputs) == 0:
            return np.empty((0, *self.shape), dtype=self.space.dtype)
        return self._ask(inputs)

    def close(self) -> None:
        """Stop the expert's process, if it has one."""
        close = getattr(self.expert, "close", None)
        if callable(close):
            close()

    def _ask(self, inputs: np.ndarray) -> np.ndarray:
        try:
            answer = self.expert(inputs)
        except UserError:
            raise
        except Exception as exc:  # the expert's own failure: one message with its name
            raise UserError(f"--expert {self.spec}: raised {type(exc).__name__}: {exc}") from None
        return self._check(np.asarray(answer), len(inputs))

    def _check(self, actions: np.ndarray, n: int) -> np.ndarray:
        shape = self.shape
        if actions.size != n * int(np.prod(shape)):
            raise UserError(
                f"--expert {self.spec}: returned actions of shape {actions.shape} for {n} "
                f"inputs; expected {(n, *shape)}"
            )
        actions = actions.reshape(n, *shape)
        if isinstance(self.space, gym.spaces.Discrete):
            if not np.issubdtype(actions.dtype, np.integer) and not np.all(np.mod(actions, 1) == 0):
                raise UserError(
                    f"--expert {self.spec}: returned non-integer actions for a Discrete space"
                )
            actions = actions.astype(np.int64)
            if not all(self.space.contains(a) for a in actions):
                raise UserError(f"--expert {self.spec}: returned an action outside {self.space}")
            return actions
        if not np.all(np.isfinite(actions)):
            bad = int(np.flatnonzero(~np.isfinite(actions).reshape(n, -1).all(axis=1))[0])
            raise UserError(
                f"--expert {self.spec}: returned a NaN or infinite action (input {bad} of {n})"
            )
        return actions.astype(self.space.dtype)
