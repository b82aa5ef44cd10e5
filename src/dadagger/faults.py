"""Fault injection for the crash tests: ``DADAGGER_CRASH_AT=point:k`` kills the process (SIGKILL)
the k-th time it reaches ``point``. Unset (always, outside tests), ``crash_point`` does nothing.
"""

from __future__ import annotations

import os
import signal
from collections import Counter

_reached: Counter[str] = Counter()


def crash_point(point: str) -> None:
    target = os.environ.get("DADAGGER_CRASH_AT")
    if not target:
        return
    name, _, k = target.partition(":")
    if name == point:
        _reached[point] += 1
        if _reached[point] == int(k or 1):
            os.kill(os.getpid(), signal.SIGKILL)
