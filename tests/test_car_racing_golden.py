"""Golden trajectories of ``dadagger/CarRacing-v0``: the env reproduces, bit for bit, the
observations, rewards, ends and infos recorded in ``tests/data/car_racing_golden.json``.

The fixture was recorded with the single-module env (before the wrapper split, commit d813405)
by ``python -m tests.test_car_racing_golden --write``; rewrite it only for an intended change.
Box2D and the numpy renderer are deterministic on one machine, so the test compares hashes
exactly; another platform's Box2D or libm could round differently (then the summaries printed on
failure show by how much).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from dadagger.envs import make_env
from dadagger.experts.car_racing_pid import CarRacingPID

FIXTURE = Path(__file__).parent / "data" / "car_racing_golden.json"
PRESET = {"action_repeat": 3, "obs_size": 48}  # car-racing-paper, dataset-construction-paper
TUNED = {"action_repeat": 3, "obs_size": 48, "target_speed": 45}  # the *-tuned presets

# name: (env_kwargs, [(driver, reset seed, max decisions), ...]); one env per case, its episodes
# run back to back, so each later reset also checks that a used env resets like a fresh one.
CASES: dict[str, tuple[dict, list[tuple[str, int, int]]]] = {
    "defaults": ({}, [("expert", 0, 300), ("random", 1, 300), ("expert", 1000, 300)]),
    "preset": (PRESET, [("expert", 1000, 300), ("random", 2, 300), ("expert", 7, 300)]),
    "tuned": (TUNED, [("expert", 1000, 500), ("random", 3, 300)]),  # the first laps: success
    "time-limit": ({"action_repeat": 3, "max_steps": 100}, [("expert", 5, 300)]),
    "no-cross-track-limit": ({"max_cross_track": None, "obs_size": 32}, [("random", 4, 200)]),
    "render": ({**PRESET, "render_mode": "rgb_array"}, [("expert", 11, 60)]),
    "gymnasium-renderer": ({"renderer": "gymnasium"}, [("expert", 12, 30)]),
}


class _Digest:
    """One sha256 per stream, fed step by step."""

    def __init__(self, *names: str) -> None:
        self.streams = {name: hashlib.sha256() for name in names}

    def add(self, name: str, value: object) -> None:
        data = value.tobytes() if isinstance(value, np.ndarray) else repr(value).encode()
        self.streams[name].update(data)

    def hexdigests(self) -> dict[str, str]:
        return {name: h.hexdigest() for name, h in self.streams.items()}


def _add_info(digest: _Digest, info: dict) -> None:
    record = info["expert_input"]
    assert record.dtype == np.float32
    digest.add("expert_input", record)
    digest.add("info", sorted((k, v) for k, v in info.items() if k != "expert_input"))


def episode(env, driver: str, seed: int, max_decisions: int) -> dict:
    """Drive one episode; hashes of each stream and a readable summary of where it ended."""
    expert = CarRacingPID(lookahead=10.0, yaw_damping=0.08)  # pinned: the expert may be retuned
    random_actions = np.random.default_rng(seed).uniform(-1, 1, (max_decisions, 1))
    digest = _Digest("obs", "reward", "ends", "expert_input", "info", "actions", "render")
    obs, info = env.reset(seed=seed)
    digest.add("obs", obs)
    _add_info(digest, info)
    total, steps = 0.0, 0
    for steps in range(1, max_decisions + 1):
        if driver == "expert":
            action = expert(info["expert_input"][None])[0]
        else:
            action = random_actions[steps - 1].astype(np.float32)
        digest.add("actions", action)
        obs, reward, terminated, truncated, info = env.step(action)
        digest.add("obs", obs)
        digest.add("reward", float(reward))
        digest.add("ends", (bool(terminated), bool(truncated)))
        _add_info(digest, info)
        if env.render_mode == "rgb_array":
            digest.add("render", env.render())
        total += float(reward)
        if terminated or truncated:
            break
    summary = {
        "decisions": steps,
        "return": total,
        "termination": info.get("termination"),
        "is_success": info.get("is_success"),
        "progress": info["progress"],
        "final_expert_input": info["expert_input"].tolist(),
        "final_obs_mean": float(obs.mean()),
    }
    return {"driver": driver, "seed": seed, "summary": summary, "sha256": digest.hexdigests()}


def run_case(name: str) -> dict:
    kwargs, episodes = CASES[name]
    env = make_env("dadagger/CarRacing-v0", **kwargs)
    spaces = {
        "observation_space": repr(env.observation_space),
        "action_space": repr(env.action_space),
    }
    runs = [episode(env, *spec) for spec in episodes]
    env.close()
    return {"env_kwargs": kwargs, **spaces, "episodes": runs}


@pytest.mark.parametrize("name", list(CASES))
def test_reproduces_the_golden_trajectories(name):
    expected = json.loads(FIXTURE.read_text())[name]
    actual = run_case(name)
    for want, got in zip(expected["episodes"], actual["episodes"], strict=True):
        assert got["sha256"] == want["sha256"], (got["summary"], want["summary"])
        assert got["summary"] == want["summary"]
    assert actual == expected


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python -m tests.test_car_racing_golden --write  (rewrites the fixture)")
    FIXTURE.write_text(json.dumps({name: run_case(name) for name in CASES}, indent=1) + "\n")
