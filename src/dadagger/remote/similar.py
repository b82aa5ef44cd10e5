"""The label a person already gave to a nearly identical state of the same batch: the page
pre-fills it instead of the learner's action, since near-duplicates are asked again and again.
"""

from __future__ import annotations

import json

import numpy as np

RADIUS = 0.1  # "nearly identical": within this many standard deviations of the batch, per feature


def similar_labels(rows: list[tuple[str, str, str, str | None]], wanted: list[str]) -> dict:
    """``rows``: (id, expert_input, obs, action or None) of one batch, JSON as stored; for each
    id of ``wanted``, the label of its nearest answered state when that one is within
    ``RADIUS`` (the features: the privileged record when there is one, else the observation,
    each scaled by its spread over the batch; RMS distance).

    Examples:
        >>> rows = [("a", "null", "[0.0, 1.0]", "[0.5]"), ("b", "null", "[0.01, 1.0]", None),
        ...         ("c", "null", "[1.0, 0.0]", None)]
        >>> similar_labels(rows, ["b", "c"])
        {'b': [0.5]}
    """
    answered = [(r[0], r[3]) for r in rows if r[3] is not None]
    if not answered or not wanted:
        return {}
    try:
        features = {
            qid: np.asarray(json.loads(exp_in if exp_in != "null" else obs), np.float64).ravel()
            for qid, exp_in, obs, _ in rows
        }
        table = np.stack(list(features.values()))
    except (ValueError, TypeError):  # ragged, or NaN as null: no neighbours
        return {}
    spread = table.std(axis=0)
    spread[spread == 0] = 1.0
    done = np.stack([features[r[0]] for r in answered]) / spread
    out = {}
    for qid in wanted:
        if qid not in features:
            continue
        gaps = np.sqrt(np.mean((done - features[qid] / spread) ** 2, axis=1))
        k = int(np.argmin(gaps))
        if gaps[k] <= RADIUS:
            out[qid] = json.loads(answered[k][1])
    return out
