"""What the labelling page says about a task: the task in a sentence, each action dimension's
name, sign and units, the names of the observation's and the privileged record's fields.

An environment gives it as ``env.metadata["labelling"]`` (the keys of :data:`BUILT_IN`'s
values); the built-in envs' are here; ``RUN_DIR/labelling.json`` (the user's) goes over both.
"""

from __future__ import annotations

import gymnasium as gym

KEYS = ("task", "actions", "observation", "expert_input", "plot")

BUILT_IN: dict[str, dict] = {
    "dadagger/PointMass-v0": {
        "task": "Push the point to the origin (the green ring): set its velocity.",
        "actions": [
            {"name": "x velocity", "minus": "left", "plus": "right"},
            {"name": "y velocity", "minus": "down", "plus": "up"},
        ],
        "observation": ["x", "y"],
        "plot": {"x": 0, "y": 1, "low": -2.0, "high": 2.0, "target": [0.0, 0.0]},
    },
    "dadagger/Chain-v0": {
        "task": "Walk the position to the target.",
        "actions": ["left", "stay", "right"],
        "observation": ["position", "target"],
    },
    "dadagger/PixelPoint-v0": {
        "task": "Keep the dot in the middle of the picture.",
        "actions": [{"name": "push", "minus": "left", "plus": "right"}],
        "expert_input": ["x (- left, + right of the middle)"],
    },
    "dadagger/Corridor-v0": {
        "task": "Steer down the corridor's centre line; turn before a corner.",
        "actions": [{"name": "turn rate", "minus": "right", "plus": "left"}],
        "observation": [
            "offset (+ left of centre, in half-widths)",
            "heading (rad, + left)",
            "distance to the next corner",
            "next corner's angle (rad, + left)",
        ],
    },
    "dadagger/CarRacing-v0": {
        "task": "Steer the car along the road (its speed is held for you); "
        "the record's signs are + right throughout.",
        "actions": [{"name": "steering", "minus": "left", "plus": "right", "units": "full lock"}],
    },
}


def describe_env(env_id: str, env: gym.Env) -> dict:
    """The env's own description (``metadata["labelling"]``), else the built-in one, else
    nothing: the page then names dimensions by index."""
    given = env.metadata.get("labelling") or env.unwrapped.metadata.get("labelling")
    found = dict(given if isinstance(given, dict) else BUILT_IN.get(env_id, {}))
    if env_id == "dadagger/CarRacing-v0" and "expert_input" not in found:
        from dadagger.envs.car_racing import EXPERT_INPUT_FIELDS  # Box2D: only when needed

        found["expert_input"] = list(EXPERT_INPUT_FIELDS)
    return {k: v for k, v in found.items() if k in KEYS}
