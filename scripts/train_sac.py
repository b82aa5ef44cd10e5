"""Train an SAC expert with Stable-Baselines3, in the background, resumable.

Every ``--checkpoint-every`` steps it saves the model and its replay buffer (temp + rename), runs
a deterministic evaluation and exports the actor as a state dict (``actor_last.pt``; the best so
far is ``actor_best.pt``). Started again on the same folder it carries on from the last checkpoint.

    python -m scripts.train_sac --env HalfCheetah-v5 --out ~/.cache/dadagger/sac \
        --steps 1000000
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from dadagger.experts.sac import actor_action, export_sb3_actor, load_actor


def evaluate(actor_path: Path, env_id: str, episodes: int, seed: int) -> tuple[float, float]:
    actor = load_actor(actor_path)
    env = gym.make(env_id)
    returns = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done, total = False, 0.0
        while not done:
            obs, reward, terminated, truncated, _ = env.step(actor_action(actor, obs[None])[0])
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return float(np.mean(returns)), float(np.std(returns))


def train(
    env_id: str, out: Path, steps: int, checkpoint_every: int, seed: int, eval_episodes: int
) -> None:
    from stable_baselines3 import SAC

    out.mkdir(parents=True, exist_ok=True)
    model_path, buffer_path = out / "model.zip", out / "replay_buffer.pkl"
    env = gym.make(env_id)
    if model_path.exists():
        model = SAC.load(model_path, env=env, device="cpu")
        if buffer_path.exists():
            model.load_replay_buffer(buffer_path)
        else:  # e.g. only the small model.zip was carried to a new machine
            model.learning_starts = model.num_timesteps + 10_000
            print(
                "no replay buffer: it refills for 10,000 steps before learning resumes", flush=True
            )
        print(f"resumed at {model.num_timesteps} steps", flush=True)
    else:
        model = SAC("MlpPolicy", env, seed=seed, device="cpu", learning_starts=10_000, verbose=0)
    log_path = out / "progress.csv"
    best = -np.inf
    if log_path.exists():
        with log_path.open() as f:
            best = max((float(r["eval_return_mean"]) for r in csv.DictReader(f)), default=-np.inf)
    while model.num_timesteps < steps:
        start = time.time()
        chunk = min(checkpoint_every, steps - model.num_timesteps)
        model.learn(chunk, reset_num_timesteps=False, progress_bar=False)
        rate = chunk / (time.time() - start)
        model.save(out / "model.tmp.zip")
        (out / "model.tmp.zip").replace(model_path)
        model.save_replay_buffer(out / "replay_buffer.tmp.pkl")
        (out / "replay_buffer.tmp.pkl").replace(buffer_path)
        export_sb3_actor(model, out / "actor_last.pt")
        mean, std = evaluate(out / "actor_last.pt", env_id, eval_episodes, seed=10_000)
        if mean > best:
            best = mean
            export_sb3_actor(model, out / "actor_best.pt")
        new_log = not log_path.exists()
        with log_path.open("a", newline="") as f:
            writer = csv.writer(f)
            if new_log:
                writer.writerow(
                    ["steps", "eval_return_mean", "eval_return_std", "steps_per_s", "time"]
                )
            writer.writerow(
                [
                    model.num_timesteps,
                    f"{mean:.1f}",
                    f"{std:.1f}",
                    f"{rate:.1f}",
                    time.strftime("%Y-%m-%dT%H:%M:%S"),
                ]
            )
        print(
            f"{model.num_timesteps} steps: eval {mean:.0f} +- {std:.0f} ({rate:.0f} steps/s), "
            f"best {best:.0f}",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--checkpoint-every", type=int, default=25_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (1 leaves a core free)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    train(
        args.env,
        args.out.expanduser(),
        args.steps,
        args.checkpoint_every,
        args.seed,
        args.eval_episodes,
    )


if __name__ == "__main__":
    main()
