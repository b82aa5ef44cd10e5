"""Car Racing: the steering-only env, its fast renderer against Gymnasium's, and the PID expert.

The lap-success test of the expert is marked slow (about 10 s); the rest takes a few seconds.
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from dadagger.envs import make_env
from dadagger.envs.car_racing import EXPERT_INPUT_FIELDS, CarRacingSteer, _fill_convex
from dadagger.experts.base import Expert
from dadagger.experts.car_racing_pid import CarRacingPID

# Nearest-colour classes for comparing frames: road greys, the two grass greens, the red of the
# car body and kerbs, the kerbs' white, black (wheels, beyond the playfield).
PALETTE = np.array(
    [(104, 104, 104), (102, 204, 102), (102, 230, 102), (204, 0, 0), (255, 0, 0)]
    + [(255, 255, 255), (0, 0, 0)]
)
PALETTE_CLASS = np.array([0, 1, 1, 2, 2, 3, 4])


def classify(image: np.ndarray) -> np.ndarray:
    distance = ((image[:, :, None, :].astype(np.int64) - PALETTE) ** 2).sum(axis=-1)
    return PALETTE_CLASS[distance.argmin(axis=-1)]


def drive(env: CarRacingSteer, steer, seed: int, max_steps: int) -> tuple[list, dict, float]:
    """Step with ``steer(info)`` until the episode ends or ``max_steps``: frames, info, return."""
    obs, info = env.reset(seed=seed)
    frames, total = [obs], 0.0
    for _ in range(max_steps):
        action = np.array([steer(info)], dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        frames.append(obs)
        total += reward
        if terminated or truncated:
            break
    return frames, info, total


def expert_steer(info: dict) -> float:
    return float(CarRacingPID()(info["expert_input"][None])[0, 0])


def test_passes_gymnasium_env_checker():
    check_env(make_env("dadagger/CarRacing-v0").unwrapped)


def test_spaces_and_reset_info():
    env = CarRacingSteer()
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (1,) and env.action_space.low[0] == -1.0
    assert obs.shape == (96, 96, 3) and obs.dtype == np.uint8
    record = info["expert_input"]
    assert record.dtype == np.float32 and record.shape == (len(EXPERT_INPUT_FIELDS),)
    assert np.all(np.isfinite(record)) and "termination" not in info
    obs, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    assert info["expert_input"].shape == record.shape and "termination" not in info
    assert np.array_equal(env.frame(), obs)


def test_unknown_renderer_is_refused():
    with pytest.raises(ValueError, match="renderer"):
        CarRacingSteer(renderer="opengl")


def test_same_seed_same_track_and_frames():
    def weave(info):
        return 0.5 * np.sin(3.0 * info["expert_input"][0]) + expert_steer(info)

    first_env, second_env = CarRacingSteer(), CarRacingSteer()
    drive(first_env, weave, seed=3, max_steps=20)  # a used env must reset like a fresh one
    first, _, _ = drive(first_env, weave, seed=7, max_steps=40)
    second, _, _ = drive(second_env, weave, seed=7, max_steps=40)
    assert np.array_equal(np.array(first), np.array(second))
    other_env = CarRacingSteer()
    other_env.reset(seed=8)
    assert other_env.track != second_env.track


def test_hard_steer_ends_off_track():
    frames, info, _ = drive(CarRacingSteer(), lambda info: 1.0, seed=1, max_steps=400)
    assert info["termination"] == "off_track" and info["is_success"] is False
    assert abs(info["expert_input"][0]) > 10.0 and len(frames) < 400


def test_expert_stays_on_track_for_300_steps():
    _, info, _ = drive(CarRacingSteer(), expert_steer, seed=2, max_steps=300)
    assert "termination" not in info
    assert abs(info["expert_input"][0]) < 3.0 and info["expert_input"][4] > 25.0  # speed held


def test_time_limit_truncates():
    env = CarRacingSteer(max_steps=30)
    obs, info = env.reset(seed=0)
    for step in range(30):
        obs, _, terminated, truncated, info = env.step(np.zeros(1, dtype=np.float32))
        assert truncated == (step == 29) and not terminated
    assert info["termination"] == "time_limit" and info["is_success"] is False


def test_leaving_the_playfield_without_cross_track_limit():
    env = CarRacingSteer(max_cross_track=None)
    _, info, _ = drive(env, lambda info: 0.0, seed=0, max_steps=3000)
    assert info["termination"] == "off_playfield" and info["is_success"] is False


def test_expert_is_stateless_and_vectorised():
    expert = CarRacingPID()
    assert isinstance(expert, Expert) and expert.uses_privileged
    env, live_actions, records = CarRacingSteer(), [], []
    _, info = env.reset(seed=4)
    for _ in range(150):
        records.append(info["expert_input"])
        live_actions.append(expert(info["expert_input"][None])[0])
        _, _, _, _, info = env.step(live_actions[-1])
    labels = expert(np.array(records)[::-1])[::-1]  # offline, as one batch, in any order
    assert labels.shape == (150, 1) and labels.dtype == np.float32
    assert np.array_equal(labels, np.array(live_actions))
    assert np.all(np.abs(labels) <= 1.0)
    with pytest.raises(ValueError, match="shape"):
        expert(np.zeros((3, 5), dtype=np.float32))


def test_fill_convex_paints_pixel_centres_later_ids_on_top():
    label = np.zeros((10, 10), dtype=np.int32)
    squares = np.array([[(2, 2), (6, 2), (6, 6), (2, 6)], [(8, 8), (8, 4), (4, 4), (4, 8)]], float)
    _fill_convex(label, squares, np.array([1, 2]))  # the second square winds the other way
    assert (label == 2).sum() == 16 and (label == 1).sum() == 12
    assert label[4:6, 4:6].tolist() == [[2, 2], [2, 2]]


def test_fast_frames_match_gymnasium_frames():
    """Same car states drawn by both renderers: >= 98% of pixels in the same colour class."""
    env, rng = CarRacingSteer(), np.random.default_rng(0)
    agreements, mads = [], []
    for seed in (1000, 1001):
        _, info = env.reset(seed=seed)
        for step in range(320):
            steer = np.clip(expert_steer(info) + rng.normal(0.0, 0.5), -1, 1)  # off-centre states
            _, _, terminated, truncated, info = env.step(np.array([steer], dtype=np.float32))
            if step % 40 == 0:
                fast, reference = env.frame("fast"), env.frame("gymnasium")
                agreements.append(np.mean(classify(fast) == classify(reference)))
                mads.append(np.mean(np.abs(fast.astype(np.int64) - reference)))
            assert not (terminated or truncated)
    print(f"pixel-class agreement min {min(agreements):.4f}, mean abs diff {np.mean(mads):.2f}")
    assert min(agreements) >= 0.98


@pytest.mark.slow
def test_expert_completes_laps():
    env = CarRacingSteer()
    ends = [drive(env, expert_steer, seed, env.max_steps)[1] for seed in range(1000, 1005)]
    assert sum(info["is_success"] for info in ends) >= 4, [info["termination"] for info in ends]
