"""The figures behind ``dadagger/CarRacing-v0``'s design: step cost, renderer fidelity, the speed
holder's run-up, track lengths and bends. ``python -m scripts.bench_car_racing [--json]`` from the
repository's root."""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.box2d.car_racing import FPS, STATE_H, STATE_W, WINDOW_H, WINDOW_W

from dadagger.envs.car_racing import make_car_racing
from dadagger.envs.car_racing.physics import CarRacingPhysics, physics_under
from dadagger.envs.car_racing.raster import FastRenderer
from dadagger.envs.car_racing.reference import gymnasium_frame
from dadagger.envs.car_racing.wrappers import HoldSpeed
from dadagger.experts.car_racing_pid import CarRacingPID
from scripts.output import print_results

# Nearest-colour classes for comparing frames: road greys, the two grass greens, the red of the
# car body and kerbs, the kerbs' white, black (wheels, beyond the playfield).
PALETTE = np.array(
    [
        (104, 104, 104),
        (102, 204, 102),
        (102, 230, 102),
        (204, 0, 0),
        (255, 0, 0),
        (255, 255, 255),
        (0, 0, 0),
    ]
)
PALETTE_CLASS = np.array([0, 1, 1, 2, 2, 3, 4])


def _steer(expert: CarRacingPID, info: dict) -> np.ndarray:
    return expert(info["expert_input"][None])[0]


def _rate(env: gym.Env, act: Callable[[dict], np.ndarray], steps: int, seed: int) -> float:
    """Steps per second of ``env`` acting ``act(info)`` from reset ``seed`` (resets not timed)."""
    _, info = env.reset(seed=seed)
    n, elapsed = 0, 0.0
    while n < steps:
        start = time.perf_counter()
        _, _, terminated, truncated, info = env.step(act(info))
        elapsed += time.perf_counter() - start
        n += 1
        if terminated or truncated:
            _, info = env.reset(seed=seed + n)
    return n / elapsed


def step_rates(steps: int, rounds: int) -> dict[str, float]:
    """Best of ``rounds`` interleaved rounds (the machine is shared): steps/s of our env (the
    expert driving from seed 1000) with each renderer and the presets' settings, and of
    Gymnasium's own ``CarRacing-v3`` (its zoom-in and bar; gas 0.2 straight ahead)."""
    expert = CarRacingPID()
    envs = {
        "ours": (make_car_racing(), lambda info: _steer(expert, info)),
        "ours_gymnasium_renderer": (
            make_car_racing(renderer="gymnasium"),
            lambda info: _steer(expert, info),
        ),
        "ours_preset_decisions": (
            make_car_racing(action_repeat=3, obs_size=48),
            lambda info: _steer(expert, info),
        ),
        "physics_only": (HoldSpeed(CarRacingPhysics(), 30.0), lambda info: _steer(expert, info)),
        "gymnasium_v3": (gym.make("CarRacing-v3"), lambda info: np.array([0.0, 0.2, 0.0])),
    }
    best = dict.fromkeys(envs, 0.0)
    for _ in range(rounds):
        for name, (env, act) in envs.items():
            n = steps // 5 if name in ("ours_gymnasium_renderer", "gymnasium_v3") else steps
            best[name] = max(best[name], _rate(env, act, n, seed=1000))
    for env, _ in envs.values():
        env.close()
    out = {f"{name}_steps_per_s": rate for name, rate in best.items()}
    out["ours_over_gymnasium_v3"] = best["ours"] / best["gymnasium_v3"]
    # physics, speed holder, record and the expert's action: everything but the image
    out["no_image_ms_per_step"] = 1000 / best["physics_only"]
    return out


def renderer_fidelity() -> dict[str, float]:
    """Both renderers on the same 16 states (noisy expert driving, seeds 1000-1001, as in the
    fidelity test): pixels in the same colour class, the colour differences, and how much of
    them is pygame's smoothscale darkening uniform colour."""
    env, rng, expert = make_car_racing(), np.random.default_rng(0), CarRacingPID()
    sim = physics_under(env, "renderer_fidelity").sim
    agreements, abs_diffs, signed_diffs = [], [], []
    for seed in (1000, 1001):
        _, info = env.reset(seed=seed)
        for step in range(320):
            steer = np.clip(_steer(expert, info) + rng.normal(0.0, 0.5), -1, 1).astype(np.float32)
            fast, _, _, _, info = env.step(steer)
            if step % 40 == 0:
                reference = gymnasium_frame(sim).astype(np.int64)
                agreements.append(np.mean(classify(fast) == classify(reference)))
                abs_diffs.append(np.mean(np.abs(fast - reference)))
                signed_diffs.append(np.mean(fast - reference))
    env.close()
    return {
        "fidelity_frames": float(len(agreements)),
        "fidelity_class_agreement_min": float(min(agreements)),
        "fidelity_class_agreement_mean": float(np.mean(agreements)),
        "fidelity_mean_abs_diff": float(np.mean(abs_diffs)),
        "fidelity_mean_fast_minus_gymnasium": float(np.mean(signed_diffs)),
        "smoothscale_darkening": _smoothscale_darkening(),
    }


def _smoothscale_darkening() -> float:
    """Mean levels that pygame's smoothscale (Gymnasium's downscale to the state image) takes
    off each non-zero channel of a uniform window in one of the palette's colours."""
    import pygame

    drops = []
    for color in PALETTE:
        window = pygame.Surface((WINDOW_W, WINDOW_H))
        window.fill(tuple(int(c) for c in color))
        scaled = pygame.surfarray.array3d(pygame.transform.smoothscale(window, (STATE_W, STATE_H)))
        drops += [c - scaled[..., i].mean() for i, c in enumerate(color) if c > 0]
    return float(np.mean(drops))


def classify(image: np.ndarray) -> np.ndarray:
    """Each pixel's nearest colour class in ``PALETTE``."""
    distance = ((image[:, :, None, :].astype(np.int64) - PALETTE) ** 2).sum(axis=-1)
    return PALETTE_CLASS[distance.argmin(axis=-1)]


def speed_holder_run_up(seeds: range) -> dict[str, float]:
    """From reset to 29 units/s under the speed holder (target 30, expert steering), with its gas
    cap of 0.2 and with full gas: steps taken, and the rear wheels' peak slip (rim speed minus
    ground speed, units/s), averaged over ``seeds``."""
    expert, out = CarRacingPID(), {}
    for max_gas in (0.2, 1.0):
        env = HoldSpeed(CarRacingPhysics(), 30.0, max_gas=max_gas)
        steps, slips = [], []
        for seed in seeds:
            _, info = env.reset(seed=seed)
            physics = physics_under(env, "speed_holder_run_up")
            car, slip = physics.car, 0.0
            for n in range(1, 501):  # noqa: B007 (the step count is read after the loop)
                _, _, terminated, _, info = env.step(_steer(expert, info))
                slip = max(slip, *(_wheel_slip(wheel) for wheel in car.wheels[2:]))
                if physics.speed() >= 29.0 or terminated:
                    break
            steps.append(n)
            slips.append(slip)
        env.close()
        out[f"run_up_gas{max_gas:g}_steps_to_29"] = float(np.mean(steps))
        out[f"run_up_gas{max_gas:g}_peak_rear_slip"] = float(np.mean(slips))
    return out


def _wheel_slip(wheel: Any) -> float:
    forward = wheel.GetWorldVector((0, 1))
    ground = forward[0] * wheel.linearVelocity[0] + forward[1] * wheel.linearVelocity[1]
    return abs(wheel.omega * wheel.wheel_rad - ground)


def tracks(seeds: range) -> dict[str, float]:
    """Generated tracks over ``seeds``: lap length (units), physics steps per lap at the default
    30 units/s, and the tightest bend radius (the record's curvature every 0.5 units): within
    the lap, and within 10 units of the start line, where the generator closes the loop."""
    env = CarRacingPhysics()
    lengths, bends, joins = [], [], []
    for seed in seeds:
        env.reset(seed=seed)
        centre = env.centre
        arc = np.arange(0.0, centre.length, 0.5)
        with np.errstate(divide="ignore"):  # straights: infinite radius
            radius = 1.0 / np.abs([centre.curvature(s) for s in arc])
        at_join = (arc < 10.0) | (arc > centre.length - 10.0)
        lengths.append(centre.length)
        bends.append(radius[~at_join].min())
        joins.append(radius[at_join].min())
    env.close()
    steps = np.array(lengths) / 30.0 * FPS
    return {
        "tracks": float(len(lengths)),
        "track_length_min": min(lengths),
        "track_length_max": max(lengths),
        "lap_steps_at_30_min": float(steps.min()),
        "lap_steps_at_30_max": float(steps.max()),
        "bend_radius_min": float(min(bends)),
        "start_line_radius_min": float(min(joins)),
    }


def frame_cost(frames: int, rounds: int) -> dict[str, float]:
    """Milliseconds per state image, each renderer alone on the same state (seed 1000): the best
    of ``rounds`` interleaved rounds of ``frames`` (a fifth as many for Gymnasium's)."""
    env = make_car_racing()
    env.reset(seed=1000)
    sim, raster = physics_under(env, "frame_cost").sim, FastRenderer()
    raster.set_road(sim.road_poly)
    renderers = {"fast": lambda: raster.draw_sim(sim), "gymnasium": lambda: gymnasium_frame(sim)}
    best = dict.fromkeys(renderers, float("inf"))
    for _ in range(rounds):
        for name, draw in renderers.items():
            draw()
            n = frames if name == "fast" else max(1, frames // 5)
            start = time.perf_counter()
            for _ in range(n):
                draw()
            best[name] = min(best[name], 1000 * (time.perf_counter() - start) / n)
    env.close()
    return {f"{name}_frame_ms": ms for name, ms in best.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--quick", action="store_true", help="fewer steps and tracks (a smoke check)"
    )
    args = parser.parse_args()
    quick = args.quick
    results: dict[str, object] = {"date": time.strftime("%Y-%m-%d"), "machine": platform.machine()}
    results |= step_rates(steps=100 if quick else 500, rounds=1 if quick else 5)
    results |= frame_cost(frames=20 if quick else 100, rounds=1 if quick else 5)
    results |= renderer_fidelity()
    results |= speed_holder_run_up(range(1000, 1002 if quick else 1010))
    results |= tracks(range(1000, 1005 if quick else 1100))
    print_results(results, as_json=args.json)


if __name__ == "__main__":
    main()
