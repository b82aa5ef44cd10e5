"""Reference drawing of the state image with Gymnasium's own pygame code, on its PRIVATE API
(``_render_road``, ``_create_image_array``): for fidelity checks of the numpy renderer only."""

from __future__ import annotations

import numpy as np
from gymnasium.envs.box2d.car_racing import STATE_H, STATE_W, WINDOW_H, WINDOW_W, CarRacing

from dadagger.envs.car_racing.raster import ZOOM_PX

# Used by the fidelity test (tests/test_car_racing.py), the benchmark
# (scripts/bench_car_racing.py) and ``renderer="gymnasium"``; a Gymnasium release that renames
# these private methods breaks only them.


def gymnasium_frame(sim: CarRacing) -> np.ndarray:
    """Gymnasium's drawing code for the state image, with our camera (no zoom-in, no bar)."""
    import pygame

    car = sim.car
    if car is None:
        raise ValueError("gymnasium_frame: the simulator has no car before its first reset()")
    hull = car.hull
    angle = -hull.angle
    scroll = pygame.math.Vector2(-hull.position[0] * ZOOM_PX, -hull.position[1] * ZOOM_PX)
    scroll = scroll.rotate_rad(angle)
    translation = (WINDOW_W / 2 + scroll[0], WINDOW_H / 4 + scroll[1])
    canvas = pygame.Surface((WINDOW_W, WINDOW_H))
    # _render_road draws on sim.surf, which Gymnasium declares as None until its render() runs
    sim.surf = canvas  # type: ignore[assignment]
    sim._render_road(ZOOM_PX, translation, angle)
    car.draw(canvas, ZOOM_PX, translation, angle, False)
    surf = pygame.transform.flip(canvas, False, True)
    return sim._create_image_array(surf, (STATE_W, STATE_H))
