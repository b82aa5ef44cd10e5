"""Number formatting and markdown tables shared by the report's sections."""

from __future__ import annotations

import math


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
