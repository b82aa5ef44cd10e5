"""dadagger: query-efficient interactive imitation learning (DADAgger, DAgger, random querying).

    >>> from dadagger import RunConfig, run
    >>> result = run(RunConfig(env="dadagger/PointMass-v0", expert="point-mass"), "runs/demo")
"""

from dadagger.config import RunConfig
from dadagger.loop import RunResult, run

__all__ = ["RunConfig", "RunResult", "run"]
