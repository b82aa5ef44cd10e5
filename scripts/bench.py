"""Benchmarks: the cost of disagreement scoring, ensembles, the Car Racing renderer, the CNN's fit,
a dataset append at 1k and 100k rows, and one loop iteration against its floor.
``python -m scripts.bench [--json] [--quick]`` from the repository's root; ratios come from one
run on one machine, so they compare like with like.
"""

from __future__ import annotations

import argparse
import functools
import platform
import tempfile
import time
from collections.abc import Callable
from unittest import mock

import gymnasium as gym
import numpy as np
import torch

from dadagger.learner.policies import Policy, mlp
from scripts.output import print_results


def naive_samples(net: Policy, obs: torch.Tensor, samples: int) -> torch.Tensor:
    """The paper's way: M full forward passes of the net with dropout on (the baseline)."""
    net.train()
    return torch.cat([net(obs) for _ in range(samples)])


def _best_of(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def _learner(obs_space: gym.spaces.Box, action_space: gym.spaces.Box, **cfg):
    from dadagger.config import NetConfig, RunConfig, ScoringConfig
    from dadagger.learner.model import Learner

    run = RunConfig(members=25, **cfg)
    return Learner(run.part(NetConfig), run.part(ScoringConfig), obs_space, action_space)


@torch.inference_mode()
def scoring(repeats: int) -> dict[str, float | dict[str, float]]:
    """The library's scoring (Learner.scores) against one plain pass and the paper's M passes."""
    steer = gym.spaces.Box(-1, 1, (1,), np.float32)
    car = _learner(
        gym.spaces.Box(0, 255, (96, 96, 3), np.uint8),
        steer,
        head="classification",
        bins=20,
        hidden=[64],
        dropout=0.5,
    )
    frames = np.random.default_rng(0).integers(0, 256, (1000, 96, 96, 3), dtype=np.uint8)
    x = torch.as_tensor(frames)
    single = _best_of(lambda: car.net.eval()(x), repeats)
    ours = _best_of(lambda: car.scores(frames), repeats)
    naive = _best_of(
        lambda: car.coding.disagreement(naive_samples(car.net, x, 25), "entropy"),
        max(1, repeats // 2),
    )
    cheetah = _learner(
        gym.spaces.Box(-np.inf, np.inf, (17,), np.float64),
        gym.spaces.Box(-1, 1, (6,), np.float32),
        hidden=[256, 128],
        activation="tanh",  # the paper's Half Cheetah learner, as results/bench.json measured
        dropout=0.1,
    )
    states = np.random.default_rng(0).normal(size=(1000, 17))
    s = torch.as_tensor(states)
    mlp_ours = _best_of(lambda: cheetah.scores(states), repeats * 5)
    mlp_naive = _best_of(
        lambda: cheetah.coding.disagreement(naive_samples(cheetah.net, s, 25), "variance"),
        repeats * 5,
    )
    members = [mlp(obs_dim=17, out_dim=6, hidden=[256, 128]).eval() for _ in range(10)]
    ensemble = mlp(obs_dim=17, out_dim=6, hidden=[256, 128], members=10).eval()
    s32 = s.float()
    loop = _best_of(lambda: [m(s32) for m in members], repeats * 5)
    vectorised = _best_of(lambda: ensemble(s32), repeats * 5)
    # where vectorising pays: small batches are overhead-bound, large compute-bound
    by_batch: dict[str, float] = {}
    for b in (1, 4, 16, 64, 256):
        rows = s32[:b]
        each = _best_of(functools.partial(_each, members, rows), repeats * 20)
        by_batch[str(b)] = each / _best_of(functools.partial(ensemble, rows), repeats * 20)
    by_batch["1000"] = loop / vectorised
    return {
        "cnn_single_pass_seconds": single,
        "cnn_m25_ours_seconds": ours,
        "cnn_m25_naive_seconds": naive,
        "cnn_m25_ours_over_single_pass": ours / single,
        "cnn_m25_naive_over_ours": naive / ours,
        "mlp_m25_ours_seconds": mlp_ours,
        "mlp_m25_naive_seconds": mlp_naive,
        "mlp_m25_naive_over_ours": mlp_naive / mlp_ours,
        "ensemble_m10_loop_seconds": loop,
        "ensemble_m10_vectorised_seconds": vectorised,
        "ensemble_m10_loop_over_vectorised": loop / vectorised,
        "ensemble_m10_batch4_loop_over_vectorised": by_batch["4"],
        "ensemble_m10_loop_over_vectorised_by_batch": by_batch,
    }


def _each(members: list[Policy], x: torch.Tensor) -> list[torch.Tensor]:
    return [m(x) for m in members]


def car_racing_steps(steps: int) -> dict[str, float]:
    """Steps/s of our renderer and of Gymnasium's, the expert driving (a realistic mix of track)."""
    from dadagger.envs import make_env
    from dadagger.experts.car_racing_pid import CarRacingPID

    expert, rates = CarRacingPID(), {}
    for renderer in ("fast", "gymnasium"):
        env = make_env("dadagger/CarRacing-v0", renderer=renderer)
        _, info = env.reset(seed=0)
        n, start = 0, time.perf_counter()
        while n < steps:
            _, _, terminated, truncated, info = env.step(expert(info["expert_input"][None])[0])
            n += 1
            if terminated or truncated:
                _, info = env.reset(seed=n)
        rates[renderer] = n / (time.perf_counter() - start)
        env.close()
    return {
        "car_racing_ours_steps_per_s": rates["fast"],
        "car_racing_gymnasium_steps_per_s": rates["gymnasium"],
        "car_racing_ours_over_gymnasium_steps_per_s": rates["fast"] / rates["gymnasium"],
    }


def fit_speed(samples: int, repeats: int) -> dict[str, float | str]:
    """CPU seconds of ``training.fit`` per 1,000 training samples per epoch (forward, backward
    and optimiser step, the validation pass included) for the Car Racing presets' CNN learner
    (car-racing-tuned: 48x48 frames, batch 64, 20 classes, bf16), in fp32 and bf16; the best
    of ``repeats`` one-epoch fits of each, interleaved. CPU time of this one-thread process, not
    wall time, so that other jobs on a shared machine inflate it less."""
    from dadagger.config import FitConfig, NetConfig, ScoringConfig
    from dadagger.experiments.sweep import load_sweep
    from dadagger.learner.model import Learner
    from dadagger.learner.training import fit

    cfg = dict(load_sweep("car-racing-tuned").runs)["dadagger-M25-a0.1-s0"].replace(
        epochs=1, patience=None, fit="scratch", device="cpu"
    )
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (samples, 48, 48, 3), dtype=np.uint8)
    steering = rng.uniform(-1, 1, (samples, 1)).astype(np.float32)
    space = gym.spaces.Box(0, 255, (48, 48, 3), np.uint8), gym.spaces.Box(-1, 1, (1,), np.float32)
    configs = {p: cfg.replace(precision=p) for p in ("fp32", "bf16")}
    learners = {
        p: Learner(c.part(NetConfig), c.part(ScoringConfig), *space) for p, c in configs.items()
    }
    best = dict.fromkeys(configs, float("inf"))
    for r in range(repeats + 1):  # the first round warms up (oneDNN builds its kernels)
        for p, c in configs.items():
            start = time.process_time()
            fit(learners[p], frames, steering, c.part(FitConfig), np.random.default_rng(r))
            if r:
                best[p] = min(best[p], time.process_time() - start)
    per_1k = {p: t / (samples * (1 - cfg.val_fraction) / 1000) for p, t in best.items()}
    return {
        "fit_seconds_per_1k_samples": per_1k[cfg.precision],
        "fit_precision": cfg.precision,
        "fit_seconds_per_1k_samples_fp32": per_1k["fp32"],
        "fit_seconds_per_1k_samples_bf16": per_1k["bf16"],
        "fit_fp32_over_bf16": per_1k["fp32"] / per_1k["bf16"],
    }


def store_append(large_rows: int, repeats: int) -> dict[str, float]:
    """Seconds to append 1,000 frames (96x96x3 uint8, random: the most bytes to write) to a
    dataset store of 1,000 rows and to one of ``large_rows`` (built by appends of 1,000), the best
    of ``repeats`` each, interleaved so that both see the same machine load; and the seconds to
    open the large store (which checks every segment against its checksum)."""
    from dadagger.storage.data import DatasetStore

    frames = np.random.default_rng(0).integers(0, 256, (1000, 96, 96, 3), dtype=np.uint8)
    batch: dict[str, np.ndarray] = {
        "obs": frames,
        "action": np.zeros((1000, 1), np.float32),
        "iteration": np.ones(1000, np.int32),
        "score": np.zeros(1000),
        "source": np.ones(1000, np.uint8),
    }

    def timed_append(store: DatasetStore) -> float:
        start = time.perf_counter()
        store.append(**batch)
        return time.perf_counter() - start

    with tempfile.TemporaryDirectory() as tmp:
        large = DatasetStore(f"{tmp}/large")
        for _ in range(large_rows // 1000):
            large.append(**batch)
        small, at_large = [], []
        for r in range(repeats + 1):  # the first round warms up
            store = DatasetStore(f"{tmp}/small-{r}")  # a fresh store of 1,000 rows each time
            store.append(**batch)
            small.append(timed_append(store))
            at_large.append(timed_append(large))
        opened = {}
        for check in ("structure", "contents"):  # a resume's open, and verify's full check
            start = time.perf_counter()
            DatasetStore(large.path, check=check)
            opened[check] = time.perf_counter() - start
    name, best_small, best_large = f"{large_rows // 1000}k", min(small[1:]), min(at_large[1:])
    return {
        "store_append_1k_seconds": best_small,
        f"store_append_{name}_seconds": best_large,
        f"store_append_{name}_over_1k": best_large / best_small,
        f"store_open_{name}_seconds": opened["structure"],
        f"store_verify_{name}_seconds": opened["contents"],
    }


class _EnvClock(gym.Wrapper):
    """Accumulates the time spent inside the simulator (step and reset)."""

    seconds = 0.0

    def step(self, action):
        start = time.perf_counter()
        out = self.env.step(action)
        _EnvClock.seconds += time.perf_counter() - start
        return out

    def reset(self, **kwargs):
        start = time.perf_counter()
        out = self.env.reset(**kwargs)
        _EnvClock.seconds += time.perf_counter() - start
        return out


def iteration_over_floor(name: str, cfg) -> dict[str, float]:
    """The last iteration's wall time over (its simulator-only time + its fit time), and the time
    its roll-out and evaluation spend outside the envs over the time inside them (the learner's
    forward passes and the stepping around them, against the physics).

    Simulator time is measured inside env.step/reset during that iteration's roll-out and
    evaluation; iteration 1 has the smallest dataset and so the shortest fit: the worst case."""
    from dadagger import run
    from dadagger.algorithm import loop

    real_make, real_iteration = loop.make_env, loop.Loop.iteration

    def iteration(self, i, bar):
        _EnvClock.seconds = 0.0  # count the last iteration only
        return real_iteration(self, i, bar)

    with (
        tempfile.TemporaryDirectory() as out,
        mock.patch.object(loop, "make_env", lambda *a, **k: _EnvClock(real_make(*a, **k))),
        mock.patch.object(loop.Loop, "iteration", iteration),
    ):
        row = run(cfg, out, progress=False).metrics[-1]
    phases = {k: row[f"{k}_seconds"] for k in ("rollout", "score", "query", "fit", "eval")}
    sim = _EnvClock.seconds
    floor = sim + phases["fit"]
    total = sum(phases.values())
    driving = phases["rollout"] + phases["eval"]  # the only phases that step the envs
    return {
        f"{name}_iteration_seconds": total,
        f"{name}_floor_seconds": floor,
        f"{name}_simulator_seconds": sim,
        f"{name}_iteration_over_floor": total / floor,
        f"{name}_outside_over_inside_env": (driving - sim) / sim,
        **{f"{name}_{k}_seconds": v for k, v in phases.items()},
    }


def _preset_run(preset: str, name: str, quick: bool):
    """Iteration 1 of a preset's run, as the preset configures it (quick: shorter episodes);
    no test episodes or one-shot refit after it, whose simulator time is no part of an
    iteration."""
    from dadagger.experiments.sweep import load_sweep

    cfg = dict(load_sweep(preset).runs)[name].replace(iterations=1, test_episodes=0, oneshot=False)
    if not quick:
        return cfg
    if cfg.env == "dadagger/CarRacing-v0":
        return cfg.replace(env_kwargs={**cfg.env_kwargs, "max_steps": 300}, epochs=2)
    return cfg.replace(max_episode_steps=200, epochs=2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--quick", action="store_true", help="fewer repeats and steps (a smoke check)"
    )
    parser.add_argument(
        "--skip",
        nargs="*",
        default=[],
        choices=["scoring", "car-racing", "fit", "store", "half-cheetah", "car-racing-iteration"],
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    results: dict[str, object] = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": platform.machine(),
        "cpu_threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }
    if "scoring" not in args.skip:
        results |= scoring(repeats=2 if args.quick else 5)
    if "car-racing" not in args.skip:
        results |= car_racing_steps(200 if args.quick else 1000)
    if "fit" not in args.skip:
        results |= fit_speed(500 if args.quick else 2000, 1 if args.quick else 5)
    if "store" not in args.skip:
        results |= store_append(10_000 if args.quick else 100_000, 2 if args.quick else 5)
    if "half-cheetah" not in args.skip:
        results |= iteration_over_floor(
            "half_cheetah", _preset_run("half-cheetah-paper", "dadagger-M25-a0.1-s0", args.quick)
        )
    if "car-racing-iteration" not in args.skip:
        results |= iteration_over_floor(
            "car_racing", _preset_run("car-racing-paper", "dadagger-M25-a0.1-s0", args.quick)
        )
    print_results(results, as_json=args.json)


if __name__ == "__main__":
    main()
