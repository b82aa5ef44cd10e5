"""One run of a sweep as a worker runs it (a local pool's process, or a Ray task)."""

from __future__ import annotations

import traceback
from collections.abc import Callable

from dadagger.config import RunConfig
from dadagger.errors import UserError


def run_one(cfg_dict: dict, path: str, on_commit: Callable[[], None] | None = None) -> dict:
    """Run or resume one run; never raises for a run's own failure (the result says so)."""
    from dadagger.algorithm.loop import run

    try:
        result = run(
            RunConfig.from_dict(cfg_dict), path, resume=True, progress=False, on_commit=on_commit
        )
    except UserError as exc:
        return {"ok": False, "error": str(exc)}
    except Exception as exc:  # any other failure of one run must not stop the sweep
        return {
            "ok": False,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
        }
    last = result.metrics[-1] if result.metrics else {}
    return {
        "ok": True,
        "queries": last.get("cumulative_queries"),
        "return": last.get("eval_return_mean"),
    }
