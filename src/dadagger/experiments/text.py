"""Number formatting and markdown tables shared by the report's sections."""

from __future__ import annotations

import math
from collections.abc import Iterable


def num(x: float | None, digits: int = 1) -> str:
    """``x`` with thousands separators; empty for None or NaN."""
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:,.{digits}f}"


def pm(x: float | None, err: float | None, digits: int) -> str:
    """``x ± err`` (just ``x`` where the error is unknown, e.g. one seed; empty for no ``x``)."""
    if x is None:
        return ""
    return num(x, digits) + ("" if err is None or math.isnan(err) else f" ± {num(err, digits)}")


def md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(r) + " |" for r in rows
    ]


def se_header(what: str, seeds: Iterable[int | None]) -> str:
    """A table header that names the report's one ± convention: the standard error over seeds.

    Examples:
        >>> se_header("final return", [5, 5]), se_header("AUC", [5, 3])
        ('final return (mean ± s.e., 5 seeds)', 'AUC (mean ± s.e. over seeds)')
    """
    counts = {n for n in seeds if n}
    over = f", {counts.pop()} seeds" if len(counts) == 1 else " over seeds"
    return f"{what} (mean ± s.e.{over})"
