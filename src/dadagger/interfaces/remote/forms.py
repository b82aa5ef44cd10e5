"""A stored query as JSON: the API's form, the page's lean one (the picture once as PNG), and
the clip the page plays on demand (the frames before and after the state)."""

from __future__ import annotations

import json

COLUMNS = (
    "id, iteration, obs, expert_input, context, frames, learner_action, "
    "obs_is_image, "  # the page's form sends an image observation as its picture only
    "frames_after"
)


def api_json(row: tuple, space: str, context: bool) -> str:
    qid, iteration, obs, exp_in, ctx, frames, learner, _, after = row
    extra = f', "context": {ctx}, "frames": {frames}, "frames_after": {after}' if context else ""
    return (
        f'{{"id": {json.dumps(qid)}, "iteration": {iteration}, "obs": {obs}, '
        f'"expert_input": {exp_in}, "learner_action": {learner}, '
        f'"action_space": {space}{extra}}}'
    )


def page_json(row: tuple, space: str, context: bool, similar: dict | None = None) -> str:
    """The page's form: an image observation as one PNG (the last frame), the frames before and
    after only counted (the page asks for them as a clip on demand, :func:`clip_json`), no
    context values of an image; ``similar``: the label of a nearly identical state and its
    labeller (see :func:`~dadagger.interfaces.remote.similar.similar_labels`)."""
    similar = similar or {}
    qid, iteration, obs, exp_in, ctx, frames, learner, is_image, after = row
    pictures = json.loads(frames)
    picture = json.dumps(pictures[-1] if pictures else None)
    shown = "null" if is_image else obs
    context_values = "[]" if is_image or not context else ctx
    return (
        f'{{"id": {json.dumps(qid)}, "iteration": {iteration}, "obs": {shown}, '
        f'"obs_is_image": {json.dumps(bool(is_image))}, "expert_input": {exp_in}, '
        f'"learner_action": {learner}, "action_space": {space}, "picture": {picture}, '
        f'"frames_before": {max(0, len(pictures) - 1)}, '
        f'"frames_after": {len(json.loads(after))}, '
        f'"context": {context_values}, "similar_label": {json.dumps(similar.get("label"))}, '
        f'"similar_by": {json.dumps(similar.get("by"))}}}'
    )


def clip_json(row: tuple) -> str:
    """The frames of a query only: ``frames`` (the states before, then this one, last) and
    ``frames_after`` (the states after it, oldest first), PNG data URLs as the API's form has
    them, without its pixel arrays."""
    qid, _, _, _, _, frames, _, _, after = row
    return f'{{"id": {json.dumps(qid)}, "frames": {frames}, "frames_after": {after}}}'
