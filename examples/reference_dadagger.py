"""DADAgger in one file: the algorithm of dadagger's loop, written plainly, on the PointMass task.

Each iteration rolls the learner out, scores every visited state by the disagreement of M dropout
masks (dropout on), asks the expert about only the alpha fraction with the highest scores,
aggregates, refits from scratch and evaluates; iteration 0 labels expert-driven episodes. DAgger
is alpha=1. Only numpy, torch and gymnasium, plus the package's toy env and scripted expert.

Every random number is drawn where the library draws it (numpy generators keyed by (seed,
iteration, phase); torch seeded before scoring and each fit) and the net does the library's
arithmetic in its order, so ``dadagger run`` with these settings, ``num_envs=1`` and
``device=cpu`` buys the same labels and reaches the same returns bit for bit
(tests/test_reference.py). With several envs the library acts on stacked observations, whose
matrix products round differently. The library adds resume, budgets, ensembles, other rules and
heads, early stopping and a dataset on disk.

    python examples/reference_dadagger.py
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from dadagger.envs.toy import PointMass, point_mass_expert

PHASES = {
    "rollout": 1,
    "select": 2,
    "fit": 3,
    "score": 4,
    "eval": 5,
}  # dadagger.algorithm.seeding.PHASES


@dataclass(frozen=True)
class Args:
    seed: int = 0
    iterations: int = 3
    initial_episodes: int = 2  # expert-driven episodes labelled before the first iteration
    rollout_episodes: int = 2  # learner episodes rolled out per iteration
    eval_episodes: int = 3  # on seeds eval_seed, eval_seed + 1, ...
    eval_seed: int = 1_000_000
    members: int = 5  # M: dropout masks per scored state
    alpha: float = 0.2  # the fraction of visited states sent to the expert
    hidden: tuple[int, ...] = (32, 32)
    dropout: float = 0.1
    epochs: int = 5
    batch_size: int = 64
    lr: float = 1e-3
    val_fraction: float = 0.1  # held out to pick the best epoch


def rng(args: Args, iteration: int, phase: str) -> np.random.Generator:
    return np.random.default_rng([args.seed, iteration, PHASES[phase]])


def seed_torch(args: Args, iteration: int, phase: str) -> None:
    torch.manual_seed(int(rng(args, iteration, phase).integers(2**63 - 1)))


class Net:
    """An MLP (linear, tanh, dropout per hidden layer) on ``(G, B, features)``: G is the number
    of dropout masks, each state copied G times after the first layer, so M masks are one pass."""

    def __init__(self, sizes: list[int], dropout: float) -> None:
        self.weights = []
        for fan_in, fan_out in itertools.pairwise(sizes):
            bound = 1 / math.sqrt(fan_in)
            w = torch.empty(fan_in, fan_out).uniform_(-bound, bound).requires_grad_()
            b = torch.empty(1, fan_out).uniform_(-bound, bound).requires_grad_()
            self.weights += [w, b]
        self.mean, self.std, self.dropout = torch.zeros(sizes[0]), torch.ones(sizes[0]), dropout

    def __call__(self, obs: torch.Tensor, masks: int = 0) -> torch.Tensor:
        """Outputs ``(max(masks, 1), B, actions)``: dropout off (masks=0) or ``masks`` masks."""
        x = ((obs - self.mean) / self.std).unsqueeze(0)
        layers = list(zip(self.weights[::2], self.weights[1::2], strict=True))
        for k, (w, b) in enumerate(layers):
            x = torch.addmm(b, x.reshape(-1, x.shape[-1]), w).reshape(*x.shape[:-1], -1)
            if k < len(layers) - 1:
                x = torch.tanh(x)
                if masks:
                    x = x.expand(masks, *x.shape[1:]) if k == 0 and masks > 1 else x
                    x = F.dropout(x, self.dropout, training=True)
        return x

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self(torch.as_tensor(obs))[0].numpy(), -1.0, 1.0)  # the action bounds


def play(env: gym.Env, seeds: np.ndarray | range, drive) -> tuple[np.ndarray, np.ndarray, list]:
    """One episode per seed: the states where ``drive`` acted, its actions, and each return."""
    states, actions, returns = [], [], []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        total, done = 0.0, False
        while not done:
            action = drive(obs[None])[0]
            states.append(obs)
            actions.append(action)
            obs, reward, terminated, truncated, _ = env.step(action)
            total, done = total + float(reward), terminated or truncated
        returns.append(total)
    return np.array(states), np.array(actions), returns


def fit(args: Args, obs: np.ndarray, labels: np.ndarray, iteration: int) -> Net:
    """A fresh net fitted with dropout on; the weights of the best validation epoch are kept."""
    r = rng(args, iteration, "fit")
    torch.manual_seed(int(r.integers(2**63 - 1)))
    net = Net([obs.shape[1], *args.hidden, labels.shape[1]], args.dropout)
    x, y = torch.as_tensor(obs), torch.as_tensor(labels)
    perm = r.permutation(len(x))
    n_val = round(args.val_fraction * len(x))  # the start set is over 10 states: the library
    val, train = perm[:n_val], perm[n_val:]  # holds no validation split below 10
    rows = x[train].double()
    net.mean, net.std = rows.mean(0).float(), rows.std(0, unbiased=False).clamp_min(1e-6).float()
    opt = torch.optim.Adam(net.weights, lr=args.lr)
    best_loss, best = float("inf"), [w.detach().clone() for w in net.weights]
    for _ in range(args.epochs):
        order = torch.as_tensor(train[r.permutation(len(train))])
        for start in range(0, len(order), args.batch_size):
            batch = order[start : start + args.batch_size]
            out = net(x[batch], masks=1)
            loss = F.mse_loss(out, y[batch].expand_as(out), reduction="none").mean(dim=(1, 2))
            opt.zero_grad(set_to_none=True)
            loss.sum().backward()
            opt.step()
        with torch.no_grad():
            out = net(x[val])
            loss = F.mse_loss(out, y[val].expand_as(out), reduction="none").mean(dim=(1, 2))
            val_loss = float(loss.sum()) * len(val) / len(val)  # the library's chunk-weighted mean
        if val_loss <= best_loss:
            best_loss, best = val_loss, [w.detach().clone() for w in net.weights]
    with torch.no_grad():
        for w, kept in zip(net.weights, best, strict=True):
            w.copy_(kept)
    return net


def dadagger(args: Args) -> dict:
    """The loop; returns the dataset (states, expert labels) and each iteration's labels and
    mean evaluation return."""
    torch.set_num_threads(1)
    env = gym.wrappers.TimeLimit(PointMass(), max_episode_steps=30)  # as registered
    first_rollout_seed = args.eval_seed + args.eval_episodes  # apart from the evaluation seeds
    queries, returns = [], []
    dataset_obs = dataset_labels = np.zeros((0, 2), np.float32)  # the aggregated dataset
    net = None
    for i in range(args.iterations + 1):
        n = args.initial_episodes if i == 0 else args.rollout_episodes
        seeds = rng(args, i, "rollout").integers(first_rollout_seed, 2**31 - 1, size=n)
        if net is None:  # iteration 0: the expert drives, and what it did is the start set
            obs, labels, _ = play(env, seeds, point_mass_expert)
            picked = np.arange(len(obs))
        else:
            obs, _, _ = play(env, seeds, net.act)  # roll the learner out (dropout off)
            seed_torch(args, i, "score")
            with torch.no_grad():  # disagreement: variance over M masks, summed over actions
                outputs = net(torch.as_tensor(obs), masks=args.members)
                scores = outputs.var(dim=0, unbiased=False).sum(dim=-1).numpy().astype(np.float64)
            k = min(len(obs), math.ceil(args.alpha * len(obs) - 1e-9))
            ties = rng(args, i, "select").permutation(len(obs))  # equal scores: a random order
            picked = np.sort(np.lexsort((ties, -scores))[:k])  # the top k, in time order
            labels = point_mass_expert(obs[picked])  # the expert sees only the picked states
        dataset_obs = np.concatenate([dataset_obs, obs[picked]])  # aggregate
        dataset_labels = np.concatenate([dataset_labels, labels])
        queries.append(len(labels))
        net = fit(args, dataset_obs, dataset_labels, i)
        eval_seeds = range(args.eval_seed, args.eval_seed + args.eval_episodes)
        returns.append(float(np.mean(play(env, eval_seeds, net.act)[2])))
    return {"obs": dataset_obs, "labels": dataset_labels, "queries": queries, "returns": returns}


if __name__ == "__main__":
    result = dadagger(Args())
    print("labels per iteration:", result["queries"])
    print("evaluation return per iteration:", [round(r, 3) for r in result["returns"]])
