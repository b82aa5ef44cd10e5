"""dadagger: query-efficient interactive imitation learning (DADAgger, DAgger, random querying).

>>> from dadagger import RunConfig, run
>>> result = run(RunConfig(env="dadagger/PointMass-v0", expert="point-mass"), "runs/demo")
"""

from typing import Any

from dadagger.config import RunConfig

__all__ = ["RunConfig", "RunResult", "run"]


def __getattr__(name: str) -> Any:
    # the loop (torch, gymnasium) is imported on first use: an expert's child process and the
    # CLI's help and error messages do not wait for it
    if name in ("run", "RunResult"):
        from dadagger import loop

        return getattr(loop, name)
    raise AttributeError(f"module 'dadagger' has no attribute {name!r}")
