"""dadagger: query-efficient interactive imitation learning (DADAgger, DAgger, random querying).

>>> import tempfile
>>> from dadagger import RunConfig, run
>>> cfg = RunConfig(env="dadagger/PointMass-v0", expert="point-mass", iterations=2)
>>> result = run(cfg, tempfile.mkdtemp(), progress=False)  # writes config, dataset, metrics
>>> [row["iteration"] for row in result.metrics]
[0, 1, 2]
"""

from typing import Any

from dadagger.config import RunConfig

__all__ = ["RunConfig", "RunResult", "run"]


def __getattr__(name: str) -> Any:
    # the loop (torch, gymnasium) is imported on first use: an expert's child process and the
    # CLI's help and error messages do not wait for it
    if name in ("run", "RunResult"):
        from dadagger.algorithm import loop

        return getattr(loop, name)
    raise AttributeError(f"module 'dadagger' has no attribute {name!r}")
