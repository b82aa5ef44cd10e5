"""Golden trajectories of ``dadagger/CarRacing-v0``: the env reproduces the observations, rewards,
ends and infos recorded in ``tests/data/car_racing_golden.json`` (hashes and summaries) and
``car_racing_golden.npz`` (the per-step arrays behind them).

Box2D, libm and the numpy renderer are deterministic on one machine, and across machines they may
round differently (a -0.0 for a 0.0, a last bit of a float32, an edge pixel). So each episode is
compared bitwise first (every stream's sha256); where a hash differs, the test compares again
with stated tolerances, and passes with a warning that names the streams and by how much, never
silently:
- exactly, always: the number of decisions, the ends (terminated, truncated) of every step, the
  termination reason and success;
- the physics: every step's privileged record and action within ``RECORD_TOL`` (absolute, in the
  record's units: metres, radians, units/s), rewards within ``REWARD_TOL`` a step;
- the pixels (observations and renders, every ``FRAME_EVERY``-th step): at most ``PIXEL_SHARE``
  of the values differ.

Re-record only for an intended change of the env (``python -m tests.test_car_racing_golden
--write``, then say why in the commit). The fixture was re-recorded with this format at the commit
that added it; its summaries and every stream's hash equal the previous recording (commit d813405,
another machine) except one: the ``render`` case's privileged-record hash, with equal values (a
platform's rounding).
"""

from __future__ import annotations

import hashlib
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from dadagger.envs import make_env
from dadagger.experts.car_racing_pid import CarRacingPID
from tests.conftest import machine

FIXTURE = Path(__file__).parent / "data" / "car_racing_golden.json"
ARRAYS = FIXTURE.with_suffix(".npz")
PRESET = {"action_repeat": 3, "obs_size": 48}  # car-racing-paper, dataset-construction-paper
TUNED = {"action_repeat": 3, "obs_size": 48, "target_speed": 45}  # the *-tuned presets
FRAME_EVERY = 10
RECORD_TOL = 1e-3
REWARD_TOL = 1e-3
PIXEL_SHARE = 0.01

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
STREAMS = ("obs", "reward", "ends", "expert_input", "info", "actions", "render")


class _Recorder:
    """One sha256 per stream, fed step by step, and the per-step arrays behind them."""

    def __init__(self) -> None:
        self.hashes = {name: hashlib.sha256() for name in STREAMS}
        self.steps: dict[str, list] = {name: [] for name in STREAMS if name != "info"}

    def add(self, name: str, value: object, frame: int | None = None) -> None:
        data = value.tobytes() if isinstance(value, np.ndarray) else repr(value).encode()
        self.hashes[name].update(data)
        if name in ("obs", "render"):
            if frame is not None and frame % FRAME_EVERY == 0:
                self.steps[name].append(np.array(value))
        elif name != "info":
            self.steps[name].append(value)

    def hexdigests(self) -> dict[str, str]:
        return {name: h.hexdigest() for name, h in self.hashes.items()}

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {f"{prefix}/{name}": np.array(values) for name, values in self.steps.items()}


def _add_info(rec: _Recorder, info: dict) -> None:
    record = info["expert_input"]
    assert record.dtype == np.float32
    rec.add("expert_input", record)
    rec.add("info", sorted((k, v) for k, v in info.items() if k != "expert_input"))


def episode(env, driver: str, seed: int, max_decisions: int) -> tuple[dict, _Recorder]:
    """Drive one episode; hashes of each stream, a readable summary of where it ended, and the
    recorder holding its per-step arrays."""
    expert = CarRacingPID(lookahead=10.0, yaw_damping=0.08)  # pinned: the expert may be retuned
    random_actions = np.random.default_rng(seed).uniform(-1, 1, (max_decisions, 1))
    rec = _Recorder()
    obs, info = env.reset(seed=seed)
    rec.add("obs", obs, frame=0)
    _add_info(rec, info)
    total, steps = 0.0, 0
    for steps in range(1, max_decisions + 1):
        if driver == "expert":
            action = expert(info["expert_input"][None])[0]
        else:
            action = random_actions[steps - 1].astype(np.float32)
        rec.add("actions", action)
        obs, reward, terminated, truncated, info = env.step(action)
        rec.add("obs", obs, frame=steps)
        rec.add("reward", float(reward))
        rec.add("ends", (bool(terminated), bool(truncated)))
        _add_info(rec, info)
        if env.render_mode == "rgb_array":
            rec.add("render", env.render(), frame=steps)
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
    result = {"driver": driver, "seed": seed, "summary": summary, "sha256": rec.hexdigests()}
    return result, rec


def run_case(name: str) -> tuple[dict, dict[str, np.ndarray]]:
    kwargs, episodes = CASES[name]
    env = make_env("dadagger/CarRacing-v0", **kwargs)
    spaces = {
        "observation_space": repr(env.observation_space),
        "action_space": repr(env.action_space),
    }
    runs, arrays = [], {}
    for i, spec in enumerate(episodes):
        result, rec = episode(env, *spec)
        runs.append(result)
        arrays |= rec.arrays(f"{name}/{i}")
    env.close()
    return {"env_kwargs": kwargs, **spaces, "episodes": runs}, arrays


def tolerant_differences(want: dict[str, np.ndarray], got: dict[str, np.ndarray]) -> list[str]:
    """What is beyond the tolerances between two episodes' arrays (keyed by stream name); empty
    where they agree within them. Ends, shapes and lengths compare exactly."""
    out = []
    for name in sorted(want):
        a, b = want[name], got[name]
        if a.shape != b.shape:
            out.append(f"{name}: shape {b.shape}, recorded {a.shape}")
        elif name == "ends":
            if not np.array_equal(a, b):
                out.append(f"ends differ at steps {np.flatnonzero((a != b).any(axis=1))[:5]}")
        elif name in ("obs", "render"):
            share = float(np.mean(a != b)) if a.size else 0.0
            if share > PIXEL_SHARE:
                out.append(f"{name}: {share:.2%} of pixel values differ (at most {PIXEL_SHARE})")
        else:
            tol = REWARD_TOL if name == "reward" else RECORD_TOL
            gap = float(np.max(np.abs(a.astype(np.float64) - b))) if a.size else 0.0
            if not gap <= tol:
                out.append(f"{name}: differs by up to {gap:.3g} (tolerance {tol})")
    return out


def _streams(arrays: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    return {k.removeprefix(prefix): v for k, v in arrays.items() if k.startswith(prefix)}


@pytest.fixture(scope="module")
def recorded() -> tuple[dict, dict[str, np.ndarray]]:
    with np.load(ARRAYS) as npz:
        return json.loads(FIXTURE.read_text()), dict(npz)


@pytest.mark.parametrize("name", list(CASES))
def test_reproduces_the_golden_trajectories(name, recorded):
    fixture, ref = recorded
    expected = fixture[name]
    actual, arrays = run_case(name)
    assert {k: v for k, v in actual.items() if k != "episodes"} == {
        k: v for k, v in expected.items() if k != "episodes"
    }
    for i, (want, got) in enumerate(zip(expected["episodes"], actual["episodes"], strict=True)):
        if got["sha256"] == want["sha256"]:
            assert got["summary"] == want["summary"]  # bitwise: this platform rounds as recorded
            continue
        exact = ("decisions", "termination", "is_success")
        assert {k: got["summary"][k] for k in exact} == {k: want["summary"][k] for k in exact}
        assert got["summary"]["return"] == pytest.approx(
            want["summary"]["return"], abs=REWARD_TOL * got["summary"]["decisions"]
        )
        prefix = f"{name}/{i}/"
        problems = tolerant_differences(_streams(ref, prefix), _streams(arrays, prefix))
        assert not problems, (got["summary"], want["summary"], problems)
        differ = sorted(k for k in want["sha256"] if got["sha256"][k] != want["sha256"][k])
        warnings.warn(
            f"{name} episode {i}: {', '.join(differ)} differ bitwise from the recording "
            f"machine's ({fixture['_recorded_on']}); equal within the stated tolerances",
            stacklevel=1,
        )


def test_the_tolerant_comparison_passes_rounding_and_catches_a_change():
    """Guard of the comparison itself: a last-bit perturbation passes, a real change does not."""
    _, base = run_case("time-limit")
    want = _streams(base, "time-limit/0/")
    nudged = {k: v.copy() for k, v in want.items()}
    nudged["expert_input"] = np.nextafter(nudged["expert_input"], np.float32(np.inf))
    nudged["obs"].reshape(-1)[:5] ^= 1  # five pixel values of ~300k differ by one level
    assert tolerant_differences(want, nudged) == []
    moved = {k: v.copy() for k, v in want.items()}
    moved["expert_input"][len(moved["expert_input"]) // 2 :, 0] += 0.01  # 1 cm off, half-way
    assert any("expert_input" in p for p in tolerant_differences(want, moved))
    shifted = {k: v.copy() for k, v in want.items()}
    shifted["obs"] = np.roll(shifted["obs"], 1, axis=2)  # every frame one pixel to the side
    assert any("obs" in p for p in tolerant_differences(want, shifted))


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python -m tests.test_car_racing_golden --write  (rewrites the fixture)")
    fixture: dict = {"_recorded_on": f"{machine()}, numpy {np.__version__}"}
    arrays: dict[str, np.ndarray] = {}
    for case in CASES:
        fixture[case], case_arrays = run_case(case)
        arrays |= case_arrays
    FIXTURE.write_text(json.dumps(fixture, indent=1) + "\n")
    np.savez_compressed(ARRAYS, **arrays)
