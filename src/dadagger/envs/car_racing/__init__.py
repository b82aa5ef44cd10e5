"""``dadagger/CarRacing-v0``: Gymnasium's CarRacing with steering-only actions, a numpy camera and
a privileged record for the expert, built as ``CarRacingPhysics`` inside one-change wrappers."""

from __future__ import annotations

import gymnasium as gym
from gymnasium.envs.box2d.car_racing import FPS, STATE_W

from dadagger.envs.car_racing.physics import CarRacingPhysics
from dadagger.envs.car_racing.track import EXPERT_INPUT_FIELDS, LOOKAHEAD
from dadagger.envs.car_racing.wrappers import (
    RENDERERS,
    ActionRepeat,
    Downsample,
    HoldSpeed,
    OffTrackTermination,
    RenderObservation,
    StateImage,
    StepLimit,
)

__all__ = ["EXPERT_INPUT_FIELDS", "LOOKAHEAD", "CarRacingPhysics", "make_car_racing"]


def make_car_racing(
    *,
    renderer: str = "fast",
    target_speed: float = 30.0,
    max_steps: int = 3000,
    max_cross_track: float | None = 10.0,
    lap_complete_percent: float = 0.95,
    action_repeat: int = 1,
    obs_size: int = STATE_W,
    render_mode: str | None = None,
) -> gym.Env:
    """The ``dadagger/CarRacing-v0`` chain; its keywords are ``gym.make``'s ``env_kwargs``.

    The figures named here come from ``python -m scripts.bench_car_racing``
    (``results/bench.md``); the expert's lap success from ``results/car-racing-expert/``.

    - ``target_speed=30`` units/s (the authors' value) for ``HoldSpeed``: no bend within a lap is
      tighter than ``bend_radius_min``, and the expert laps every test track at this speed, so a
      lap is a pure steering problem. Gas (0.05 per unit/s of error) is capped at 0.2: full gas
      spins the rear wheels to save a few steps of run-up (``run_up_gas*``).
    - ``max_steps=3000`` physics steps (``StepLimit``, ``truncated``) instead of Gymnasium's 1,000,
      which a lap at 30 units/s and 50 FPS exceeds (``lap_steps_at_30_*``).
    - ``max_cross_track=10`` units (``OffTrackTermination``; ``None``: off), the authors'
      threshold: the road's half-width is 6.67 (``TRACK_WIDTH``), so 10 leaves 3.3 units of
      grass to recover on.
    - ``action_repeat=k`` (``ActionRepeat``) holds each steering command for k physics steps
      (the speed holder, the end checks and the step limit still act every physics step), and
      ``StateImage`` draws one frame after them; ``obs_size`` (a divisor of 96, ``Downsample``)
      area-averages the frame, e.g. to 48x48. The presets say which they use.
    - ``renderer``: ``"fast"`` (numpy) or ``"gymnasium"`` (pygame; slow, for comparison: see
      ``fidelity_*``); ``render_mode="rgb_array"``: ``render()`` returns the observation.

    Episode ends, ``info["termination"]`` (and ``info["is_success"]``, only at the end):
    ``lap_complete`` (the only success), ``off_playfield``, ``off_track``, ``time_limit``.
    ``info["expert_input"]`` (reset and every step) and ``info["progress"]`` (every step) come
    from ``CarRacingPhysics``.

    Examples:
        >>> env = make_car_racing(action_repeat=3, obs_size=48)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, info["expert_input"].shape, env.action_space.shape
        ((48, 48, 3), (17,), (1,))
    """
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be 'fast' or 'gymnasium', got {renderer!r}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be positive, got {max_steps}")
    if action_repeat < 1 or obs_size < 1 or STATE_W % obs_size:
        raise ValueError(
            f"need action_repeat >= 1 and obs_size dividing {STATE_W}, got "
            f"{action_repeat} and {obs_size}"
        )
    env: gym.Env = HoldSpeed(
        CarRacingPhysics(lap_complete_percent=lap_complete_percent), target_speed
    )
    if max_cross_track is not None:
        env = OffTrackTermination(env, max_cross_track)
    env = StepLimit(env, max_steps)
    if action_repeat > 1:
        env = ActionRepeat(env, action_repeat)
    env = StateImage(env, renderer)
    if obs_size != STATE_W:
        env = Downsample(env, STATE_W // obs_size)
    return RenderObservation(env, render_mode)


# gym.make reads an entry point's render modes to resolve "human" and "*_list" as for a class.
make_car_racing.metadata = {  # type: ignore[attr-defined]
    "render_modes": ["rgb_array"],
    "render_fps": FPS,
}
