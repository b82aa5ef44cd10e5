"""Car Racing end to end: the registered env's spaces and ends, the fast renderer against
Gymnasium's, and the PID expert. The expert's lap test is in the learning tier (about 10 s)."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.envs.box2d.car_racing import TRACK_DETAIL_STEP, TRACK_TURN_RATE

from dadagger.envs import make_env
from dadagger.envs.car_racing import EXPERT_INPUT_FIELDS, make_car_racing
from dadagger.envs.car_racing.raster import fill_convex
from dadagger.envs.car_racing.reference import gymnasium_frame
from dadagger.experts.base import Expert
from dadagger.experts.car_racing_pid import CarRacingPID
from scripts.bench_car_racing import classify, speed_holder_run_up, tracks


def drive(env, steer, seed: int, max_steps: int) -> tuple[list, dict, float]:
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


def test_spaces_and_reset_info():
    env = make_env("dadagger/CarRacing-v0")
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (1,) and env.action_space.low[0] == -1.0
    assert obs.shape == (96, 96, 3) and obs.dtype == np.uint8
    record = info["expert_input"]
    assert record.dtype == np.float32 and record.shape == (len(EXPERT_INPUT_FIELDS),)
    assert np.all(np.isfinite(record)) and "termination" not in info
    obs, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    assert info["expert_input"].shape == record.shape and "termination" not in info
    assert 0.0 <= info["progress"] < 0.01


def test_preset_settings_shape_the_observation():
    env = make_env("dadagger/CarRacing-v0", action_repeat=3, obs_size=48, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == obs.shape == (48, 48, 3)
    assert np.array_equal(env.render(), obs)


@pytest.mark.parametrize(
    "kwargs", [{"renderer": "opengl"}, {"max_steps": 0}, {"action_repeat": 0}, {"obs_size": 50}]
)
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        make_car_racing(**kwargs)


def test_same_seed_same_track_and_frames():
    def weave(info):
        return 0.5 * np.sin(3.0 * info["expert_input"][0]) + expert_steer(info)

    first_env, second_env = make_car_racing(), make_car_racing()
    drive(first_env, weave, seed=3, max_steps=20)  # a used env must reset like a fresh one
    first, _, _ = drive(first_env, weave, seed=7, max_steps=40)
    second, _, _ = drive(second_env, weave, seed=7, max_steps=40)
    assert np.array_equal(np.array(first), np.array(second))
    other_env = make_car_racing()
    other_env.reset(seed=8)
    assert other_env.unwrapped.track != second_env.unwrapped.track


def test_hard_steer_ends_off_track():
    frames, info, _ = drive(make_car_racing(), lambda info: 1.0, seed=1, max_steps=400)
    assert info["termination"] == "off_track" and info["is_success"] is False
    assert abs(info["expert_input"][0]) > 10.0 and len(frames) < 400


def test_expert_stays_on_track_for_300_steps():
    _, info, _ = drive(make_car_racing(), expert_steer, seed=2, max_steps=300)
    assert "termination" not in info
    assert abs(info["expert_input"][0]) < 3.0 and info["expert_input"][4] > 25.0  # speed held


def test_time_limit_truncates():
    env = make_car_racing(max_steps=30)
    _, info = env.reset(seed=0)
    for step in range(30):
        _, _, terminated, truncated, info = env.step(np.zeros(1, dtype=np.float32))
        assert truncated == (step == 29) and not terminated
    assert info["termination"] == "time_limit" and info["is_success"] is False


def test_time_limit_counts_physics_steps_under_action_repeat():
    env = make_car_racing(max_steps=10, action_repeat=3)
    env.reset(seed=0)
    ends = [env.step(np.zeros(1, dtype=np.float32))[3] for _ in range(4)]
    assert ends == [False, False, False, True]  # 3 + 3 + 3 + 1 physics steps


def test_leaving_the_playfield_without_cross_track_limit():
    env = make_car_racing(max_cross_track=None)
    _, info, _ = drive(env, lambda info: 0.0, seed=0, max_steps=3000)
    assert info["termination"] == "off_playfield" and info["is_success"] is False


def test_expert_is_stateless_and_vectorised():
    expert = CarRacingPID()
    assert isinstance(expert, Expert) and expert.uses_privileged
    env, live_actions, records = make_car_racing(), [], []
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
    fill_convex(label, squares, np.array([1, 2]))  # the second square winds the other way
    assert (label == 2).sum() == 16 and (label == 1).sum() == 12
    assert label[4:6, 4:6].tolist() == [[2, 2], [2, 2]]


def test_fast_frames_match_gymnasium_frames():
    """Same car states drawn by both renderers: >= 98% of pixels in the same colour class."""
    env, rng = make_car_racing(), np.random.default_rng(0)
    agreements, mads = [], []
    for seed in (1000, 1001):
        _, info = env.reset(seed=seed)
        for step in range(320):
            steer = np.clip(expert_steer(info) + rng.normal(0.0, 0.5), -1, 1)  # off-centre states
            fast, _, terminated, truncated, info = env.step(np.array([steer], dtype=np.float32))
            if step % 40 == 0:
                reference = gymnasium_frame(env.unwrapped.sim)
                agreements.append(np.mean(classify(fast) == classify(reference)))
                mads.append(np.mean(np.abs(fast.astype(np.int64) - reference)))
            assert not (terminated or truncated)
    print(f"pixel-class agreement min {min(agreements):.4f}, mean abs diff {np.mean(mads):.2f}")
    assert min(agreements) >= 0.98


def test_benchmark_design_figures_hold_on_a_few_tracks():
    """The claims behind the defaults, from the benchmark's own functions (not its timings)."""
    run_up = speed_holder_run_up(range(1000, 1001))
    assert run_up["run_up_gas1_steps_to_29"] < run_up["run_up_gas0.2_steps_to_29"] < 70
    slips = run_up["run_up_gas0.2_peak_rear_slip"], run_up["run_up_gas1_peak_rear_slip"]
    assert slips[0] < 6.0 < 20.0 < slips[1]
    geometry = tracks(range(1000, 1002))
    # within a lap, the generator turns at most TRACK_TURN_RATE per TRACK_DETAIL_STEP
    assert geometry["bend_radius_min"] == pytest.approx(TRACK_DETAIL_STEP / TRACK_TURN_RATE)
    assert 900 < geometry["track_length_min"] <= geometry["track_length_max"] < 1200


@pytest.mark.learning
def test_expert_completes_laps():
    env = make_car_racing()
    ends = [drive(env, expert_steer, seed, 3000)[1] for seed in range(1000, 1005)]
    assert sum(info["is_success"] for info in ends) >= 4, [info["termination"] for info in ends]
