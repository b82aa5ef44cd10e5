"""How a benchmark prints its figures: one JSON object (``--json``, the committed form under
``results/``), or one aligned line per figure for reading."""

from __future__ import annotations

import json


def print_results(results: dict[str, object], *, as_json: bool) -> None:
    """``results`` as JSON (indented) or as ``key value`` lines, floats to 4 significant digits."""
    if as_json:
        print(json.dumps(results, indent=2))
        return
    width = max(map(len, results), default=0)
    for key, value in results.items():
        shown = f"{value:.4g}" if isinstance(value, float) else value
        print(f"{key:{width}} {shown}")
