"""Child processes that do not outlive their parent: a sweep's workers and an expert's process
call ``die_with_parent`` first, so a killed parent leaves no child holding its locks or pipes."""

from __future__ import annotations

import contextlib
import os
import signal
import sys


def die_with_parent(parent: int) -> None:
    """Have the kernel SIGKILL this process when ``parent`` dies (Linux's PR_SET_PDEATHSIG; a
    no-op elsewhere), and exit now if ``parent`` is already gone (it died before the call)."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    if os.getppid() != parent:
        os._exit(1)
