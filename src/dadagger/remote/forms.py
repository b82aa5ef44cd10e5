"""A stored query as JSON: the API's form, and the page's lean one (the picture once as PNG)."""

from __future__ import annotations

import json

COLUMNS = (
    "id, iteration, obs, expert_input, context, frames, learner_action, "
    "obs_is_image"  # the page's form sends an image observation as its picture only
)


def api_json(row: tuple, space: str, context: bool) -> str:
    qid, iteration, obs, exp_in, ctx, frames, learner, _ = row
    extra = f', "context": {ctx}, "frames": {frames}' if context else ""
    return (
        f'{{"id": {json.dumps(qid)}, "iteration": {iteration}, "obs": {obs}, '
        f'"expert_input": {exp_in}, "learner_action": {learner}, '
        f'"action_space": {space}{extra}}}'
    )


def page_json(row: tuple, space: str, context: bool, similar: object = None) -> str:
    """The page's form: an image observation as one PNG (the last frame), the frames before
    only counted (the page asks for them as a clip on demand), no context values of an image."""
    qid, iteration, obs, exp_in, ctx, frames, learner, is_image = row
    pictures = json.loads(frames)
    picture = json.dumps(pictures[-1] if pictures else None)
    shown = "null" if is_image else obs
    context_values = "[]" if is_image or not context else ctx
    return (
        f'{{"id": {json.dumps(qid)}, "iteration": {iteration}, "obs": {shown}, '
        f'"obs_is_image": {json.dumps(bool(is_image))}, "expert_input": {exp_in}, '
        f'"learner_action": {learner}, "action_space": {space}, "picture": {picture}, '
        f'"frames_before": {max(0, len(pictures) - 1)}, "context": {context_values}, '
        f'"similar_label": {json.dumps(similar)}}}'
    )
