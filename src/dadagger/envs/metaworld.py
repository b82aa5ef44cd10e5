"""Meta-World's manipulation tasks as ``dadagger/MetaWorld-v0``, each episode a function of its
reset seed (``pip install -e ".[metaworld]"``, in the same pip call as the project).

Meta-World's ``Meta-World/MT1`` picks an episode's task (where the object and the goal are) from
an rng that ``reset(seed=...)`` reseeds only after the pick, and samples its 50 tasks at ``make``
from an unseeded rng: two fresh envs reset with one seed start elsewhere, and a used env resets
unlike a fresh one. Here the 50 tasks are fixed by ``task_seed`` and ``reset(seed=s)`` seeds the
pick from ``s`` first. By default an episode ends at its first success (Meta-World's own
evaluation does the same; MT1 alone runs its 500 steps), so ``info["success"]`` at the end says
whether the task was done.
"""

from __future__ import annotations

import gymnasium as gym
from gymnasium.utils import seeding

from dadagger.errors import UserError

INSTALL = 'pip install -e ".[metaworld]" (one pip call with the project: it pins mujoco 3.3.0)'


def _metaworld():
    try:
        import metaworld
    except ImportError:
        raise UserError(f"dadagger/MetaWorld-v0 needs Meta-World: {INSTALL}") from None
    return metaworld


def tasks() -> list[str]:
    """The names of Meta-World's tasks (``pick-place-v3``, ...)."""
    return sorted(_metaworld().ALL_V3_ENVIRONMENTS)


class SeededTasks(gym.Wrapper):
    """``reset(seed=s)`` picks the task from ``s`` too (see the module's docstring)."""

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.unwrapped.np_random, _ = seeding.np_random(seed)
        return self.env.reset(seed=seed, options=options)


def make_metaworld(
    task: str = "pick-place-v3",
    *,
    task_seed: int = 0,
    terminate_on_success: bool = True,
    render_mode: str | None = None,
) -> gym.Env:
    """One Meta-World task (``task``, a name of :func:`tasks`); ``task_seed`` fixes its 50
    object and goal placements, the reset seed picks one of them."""
    metaworld = _metaworld()
    if task not in metaworld.ALL_V3_ENVIRONMENTS:
        raise UserError(f"--env-kwargs task={task!r}: not a Meta-World task (one of {tasks()})")
    env = gym.make(
        "Meta-World/MT1",
        env_name=task,
        seed=task_seed,
        render_mode=render_mode,
        disable_env_checker=True,  # its observation bounds warn on every make
    )
    env.get_wrapper_attr("toggle_terminate_on_success")(terminate_on_success)
    return SeededTasks(env)
