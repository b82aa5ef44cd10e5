"""The label a person already gave to a nearly identical state of the same batch: the page
pre-fills it instead of the learner's action, since near-duplicates are asked again and again.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

RADIUS = 0.1  # "nearly identical": within this many standard deviations of the batch, per feature


@dataclass(frozen=True)
class BatchFeatures:
    """``table (n, d)``: each query's features (its privileged record when there is one, else its
    observation) divided by their spread over the batch; ``index``: query id -> row."""

    index: dict[str, int]
    table: np.ndarray | None  # None: the batch's features are ragged or hold NaN


def batch_features(rows: list[tuple[str, str, str]]) -> BatchFeatures:
    """``rows``: (id, expert_input, obs) of one batch, JSON as stored."""
    index = {qid: k for k, (qid, _, _) in enumerate(rows)}
    try:
        table = np.stack(
            [
                np.asarray(json.loads(exp_in if exp_in != "null" else obs), np.float64).ravel()
                for _, exp_in, obs in rows
            ]
        )
    except (ValueError, TypeError):  # ragged, or NaN stored as null: no neighbours
        return BatchFeatures(index, None)
    spread = table.std(axis=0)
    spread[spread == 0] = 1.0
    return BatchFeatures(index, table / spread)


def similar_labels(
    features: BatchFeatures, answered: list[tuple[str, str, str | None]], wanted: list[str]
) -> dict[str, dict]:
    """For each id of ``wanted``, the latest label of a nearly identical answered state, one
    within ``RADIUS`` (RMS distance of the scaled features): ``{"label": action, "by": its
    labeller's name, or None for the run's own token}``. ``answered``: (id, action JSON,
    labeller), the latest answer first (a person's later label of a state says what they
    want now).

    Examples:
        >>> batch = batch_features([("a", "null", "[0.0, 1.0]"), ("b", "null", "[0.01, 1.0]"),
        ...                         ("c", "null", "[1.0, 0.0]"), ("d", "null", "[0.0, 1.0]")])
        >>> similar_labels(batch, [("d", "[0.3]", "ana"), ("a", "[0.5]", None)], ["b", "c"])
        {'b': {'label': [0.3], 'by': 'ana'}}
    """
    done = [row for row in answered if row[0] in features.index]
    if features.table is None or not done or not wanted:
        return {}
    labelled = features.table[[features.index[qid] for qid, _, _ in done]]
    out: dict[str, dict] = {}
    for qid in wanted:
        if qid in features.index:
            gaps = np.sqrt(np.mean((labelled - features.table[features.index[qid]]) ** 2, axis=1))
            near = np.flatnonzero(gaps <= RADIUS)
            if near.size:
                _, action, by = done[int(near[0])]  # the latest of them
                out[qid] = {"label": json.loads(action), "by": by}
    return out
