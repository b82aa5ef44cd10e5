"""The interactive loop: roll out, score, select, query, aggregate, fit, evaluate, record.

DAgger, random querying and DADAgger are this one loop with different selection rules.
Each iteration is committed to the run directory as a unit; labels are durable as soon as the
expert returns them, and a resumed run re-uses them instead of asking again.
"""

from __future__ import annotations

import json
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from dadagger import selection
from dadagger.config import EXTENDABLE_KEYS, RunConfig
from dadagger.data import SOURCES, DatasetStore, content_sha256
from dadagger.envs import make_env
from dadagger.errors import UserError
from dadagger.experts import CountingExpert, load_expert
from dadagger.faults import crash_point
from dadagger.learner import Learner
from dadagger.rollout import Episodes, run_episodes
from dadagger.rundir import RunDir, atomic_write_json
from dadagger.training import fit

PHASES = {"rollout": 1, "select": 2, "fit": 3, "score": 4, "eval": 5, "query": 6, "test": 7}


@dataclass(frozen=True)
class RunResult:
    path: Path
    metrics: list[dict]
    best_iteration: int | None


def run(cfg: RunConfig, out: str | Path, *, resume: bool = False, progress: bool = True) -> RunResult:
    """Run (or, with ``resume``, continue) the loop of ``cfg`` in the directory ``out``."""
    run_dir = RunDir(out)
    try:
        loop = Loop(cfg, run_dir, resume)
        bar = tqdm(range(loop.next_iteration, cfg.iterations + 1), desc=str(out), disable=not progress,
                   initial=loop.next_iteration, total=cfg.iterations + 1, unit="iter")
        for i in bar:
            loop.iteration(i, bar)
        if cfg.test_episodes and loop.stale("test"):
            loop.test()
        if cfg.oneshot and loop.stale("oneshot"):
            loop.oneshot()
        return RunResult(run_dir.path, loop.state["metrics"], loop.state["best"]["iteration"])
    finally:
        run_dir.close()


class Loop:
    def __init__(self, cfg: RunConfig, run_dir: RunDir, resume: bool) -> None:
        self.cfg, self.dir = cfg, run_dir
        self.state = _restore(cfg, run_dir, resume)
        torch.set_num_threads(cfg.threads)
        expert = load_expert(cfg.expert)  # first: a user's expert module may register its env
        self.envs = [make_env(cfg.env, **_env_kwargs(cfg)) for _ in range(cfg.num_envs)]
        space = self.envs[0].action_space
        self.expert = CountingExpert(expert, space, spec=cfg.expert, timeout=cfg.expert_timeout)
        self.learner = Learner(cfg, self.envs[0].observation_space, space)
        self.store = DatasetStore(run_dir.dataset_path)
        self.next_iteration = self.state["completed"] + 1
        if self.state["completed"] >= 0:
            _check_prefix(self.store, self.state, run_dir)
            self.learner.net.load_state_dict(run_dir.load_checkpoint(self.state["checkpoints"][-1]))

    def iteration(self, i: int, bar) -> None:
        cfg, seconds = self.cfg, {}
        timed = _timer(seconds, bar, i, cfg.seed)
        paid = self._labels_of(i)  # labels bought before a crash in this iteration
        with timed("rollout"):
            eps = self._initial_episodes(paid) if i == 0 else self._episodes(self._rollout_seeds(i), self._learner_drives)
        with timed("score"):
            scores = self.learner.scores(eps.obs) if cfg.method in ("dadagger", "threshold") and i > 0 \
                else np.full(len(eps.obs), np.nan)
            picked = self._select(scores, i) if i > 0 else np.arange(len(eps.obs))
        with timed("query"):
            if paid is None and len(picked):
                inputs = eps.expert_input if self.expert.uses_privileged else eps.obs
                labels = eps.actions if i == 0 else self.expert(inputs[picked])
                self._aggregate(eps, picked, labels, scores, i)
            bought = self._labels_of(i)
            n_queries = 0 if bought is None else len(bought["obs"])
            n_visited = n_queries if i == 0 else len(eps.obs)  # iteration 0: the expert drove
        with timed("fit"):
            crash_point("fit")
            train_loss, val_loss = fit(self.learner, self.store["obs"], self.store["action"], cfg,
                                       _rng(cfg.seed, i, "fit")) if len(self.store) else (np.nan, np.nan)
        with timed("eval"):
            ev = self._episodes(self._eval_seeds(), self._learner_drives)
        self._commit(i, {
            "iteration": i, "visited_states": n_visited, "queries": n_queries,
            "cumulative_queries": sum(r["queries"] for r in self.state["metrics"]) + n_queries,
            "dataset_size": len(self.store), "eval_return_mean": _mean(ev.returns),
            "eval_return_std": float(np.std(ev.returns)) if len(ev.returns) else None,
            "eval_success_rate": ev.success_rate, "eval_episode_length": _mean(ev.lengths),
            "train_loss": train_loss, "val_loss": val_loss, "mean_score": _nanmean(scores),
            "selected_mean_score": _nanmean(scores[picked]), **{f"{k}_seconds": v for k, v in seconds.items()},
        })

    def stale(self, name: str) -> bool:
        """Whether test.json / oneshot.json is missing, or from another final iteration or test
        episode count (a run extended, or resumed with another ``test_episodes``)."""
        record = self.state.get(name, {})
        tests = len(record.get("returns" if name == "test" else "test_returns", []))
        return record.get("iteration") != self.cfg.iterations or tests != self.cfg.test_episodes

    def test(self) -> None:
        """The final policy on ``test_episodes`` further unseen episodes (seeds below eval_seed)."""
        cfg, start = self.cfg, time.perf_counter()
        torch.manual_seed(int(_rng(cfg.seed, cfg.iterations, "test").integers(2**63 - 1)))
        ev = self._episodes(self._test_seeds(), self._learner_drives)
        self._finish("test", {"iteration": cfg.iterations, **_numbers(ev, ""),
                              "seconds": time.perf_counter() - start})

    def oneshot(self) -> None:
        """The paper's dataset-construction check: a fresh learner, fitted once on the final
        dataset, evaluated on the evaluation seeds (and on the test seeds, if any)."""
        cfg, start = self.cfg, time.perf_counter()
        torch.manual_seed(int(_rng(cfg.seed, cfg.iterations + 1, "rollout").integers(2**63 - 1)))  # its init
        fresh = Learner(cfg, self.envs[0].observation_space, self.envs[0].action_space)
        train_loss, val_loss = fit(fresh, self.store["obs"], self.store["action"], cfg,
                                   _rng(cfg.seed, cfg.iterations + 1, "fit"))
        torch.manual_seed(int(_rng(cfg.seed, cfg.iterations + 1, "eval").integers(2**63 - 1)))

        def drives(obs: np.ndarray, _: np.ndarray | None) -> np.ndarray:
            return fresh.act(obs)

        record = {"iteration": cfg.iterations, "dataset_size": len(self.store), "train_loss": train_loss,
                  "val_loss": val_loss, **_numbers(self._episodes(self._eval_seeds(), drives), "eval_")}
        if cfg.test_episodes:
            torch.manual_seed(int(_rng(cfg.seed, cfg.iterations + 1, "test").integers(2**63 - 1)))
            record |= _numbers(self._episodes(self._test_seeds(), drives), "test_")
        self._finish("oneshot", {**record, "seconds": time.perf_counter() - start})

    def _finish(self, name: str, record: dict) -> None:
        """Record a post-loop result in ``NAME.json`` and state.json."""
        self.state[name] = record
        atomic_write_json(self.dir.path / f"{name}.json", record)
        self.dir.commit(self.state)

    def _eval_seeds(self) -> range:
        return range(self.cfg.eval_seed, self.cfg.eval_seed + self.cfg.eval_episodes)

    def _test_seeds(self) -> range:
        return range(self.cfg.eval_seed - self.cfg.test_episodes, self.cfg.eval_seed)

    def _select(self, scores: np.ndarray, i: int) -> np.ndarray:
        cfg, rng = self.cfg, _rng(self.cfg.seed, i, "select")
        if cfg.method == "dagger":
            return selection.select_all(len(scores))
        if cfg.method == "random":
            return selection.random_alpha(len(scores), cfg.alpha, rng)
        if cfg.method == "threshold":
            return selection.above_threshold(scores, cfg.threshold)
        return selection.top_alpha(scores, cfg.alpha, rng)

    def _aggregate(self, eps: Episodes, picked: np.ndarray, labels: np.ndarray, scores: np.ndarray, i: int) -> None:
        batch = {"obs": eps.obs[picked], "action": labels, "iteration": np.full(len(picked), i, np.int32),
                 "score": scores[picked].astype(np.float64),
                 "source": np.full(len(picked), SOURCES["initial" if i == 0 else "queried"], np.uint8)}
        if eps.expert_input is not None:
            batch["expert_input"] = eps.expert_input[picked]
        self.store.append(**batch)

    def _labels_of(self, i: int) -> dict[str, np.ndarray] | None:
        if not len(self.store):
            return None
        rows = self.store["iteration"] == i
        return {k: v[rows] for k, v in self.store.columns.items()} if rows.any() else None

    def _initial_episodes(self, paid: dict | None) -> Episodes:
        if paid is not None or self.cfg.initial_episodes == 0:  # resumed, or empty start
            return _no_episodes(self.envs[0])
        seeds = self._rollout_seeds(0, self.cfg.initial_episodes)
        return self._episodes(seeds, lambda obs, inp: self.expert(inp if self.expert.uses_privileged else obs))

    def _learner_drives(self, obs: np.ndarray, _: np.ndarray | None) -> np.ndarray:
        crash_point("drive")
        return self.learner.act(obs)

    def _episodes(self, seeds, driver) -> Episodes:
        seeds = list(seeds)
        if not seeds:
            return _no_episodes(self.envs[0])
        return run_episodes(self.envs, driver, seeds, record_expert_input=self.expert.uses_privileged)

    def _rollout_seeds(self, i: int, n: int | None = None) -> np.ndarray:
        low = self.cfg.eval_seed + self.cfg.eval_episodes  # disjoint from the evaluation seeds
        return _rng(self.cfg.seed, i, "rollout").integers(low, 2**31 - 1, size=n or self.cfg.rollout_episodes)

    def _commit(self, i: int, row: dict) -> None:
        state = self.state
        if not self.dir.config_path.exists():  # written once the expert has answered well
            atomic_write_json(self.dir.config_path, self.cfg.to_dict())
        state["checkpoints"].append(self.dir.save_checkpoint(f"iter_{i:04d}", self.learner.net.state_dict()))
        state["metrics"].append(row)
        best = row["eval_return_mean"]
        if best is not None and (state["best"]["iteration"] is None or best >= state["best"]["eval_return_mean"]):
            state["best"] = {"iteration": i, "eval_return_mean": best,
                             **self.dir.save_checkpoint("best", self.learner.net.state_dict())}
        crash_point("commit")
        state.update(completed=i, dataset_rows=len(self.store), dataset_sha256=self.store.checksum())
        self.dir.commit(state)


def _restore(cfg: RunConfig, run_dir: RunDir, resume: bool) -> dict:
    saved = run_dir.read_state()
    if (run_dir.config_path.exists() or run_dir.dataset_path.exists()) and not resume:
        raise UserError(f"{run_dir.path} already holds a run: pass --resume to continue it, or another --out")
    if run_dir.config_path.exists():
        # through RunConfig, so keys added to it since the run started take their defaults
        old = RunConfig.from_dict(json.loads(run_dir.config_path.read_text()), str(run_dir.config_path)).to_dict()
        diff = sorted(k for k in set(old) | set(cfg.to_dict()) if old.get(k) != cfg.to_dict().get(k))
        if set(diff) - EXTENDABLE_KEYS:
            raise UserError(f"{run_dir.config_path}: the saved config differs from the given one in {', '.join(diff)}")
        if cfg.iterations < (saved or {}).get("completed", -1):
            raise UserError(f"--iterations {cfg.iterations}: the run already completed {saved['completed']}")
        if diff:
            atomic_write_json(run_dir.config_path, cfg.to_dict())
    return saved or {"completed": -1, "metrics": [], "checkpoints": [], "dataset_rows": 0,
                     "best": {"iteration": None, "eval_return_mean": None}}


def _check_prefix(store: DatasetStore, state: dict, run_dir: RunDir) -> None:
    n = state["dataset_rows"]
    prefix = {k: v[:n] for k, v in store.columns.items()}
    if len(store) < n or content_sha256(prefix) != state["dataset_sha256"]:
        raise UserError(f"{run_dir.dataset_path}: does not match state.json (damaged, or from another run)")


def _env_kwargs(cfg: RunConfig) -> dict:
    extra = {"max_episode_steps": cfg.max_episode_steps} if cfg.max_episode_steps else {}
    return {**cfg.env_kwargs, **extra}


def _no_episodes(env) -> Episodes:
    obs_space, act_space = env.observation_space, env.action_space
    return Episodes(np.empty((0, *obs_space.shape), obs_space.dtype), None,
                    np.empty((0, *act_space.shape), act_space.dtype), np.empty(0), np.empty(0, int), [])


def _rng(seed: int, iteration: int, phase: str) -> np.random.Generator:
    return np.random.default_rng([seed, iteration, PHASES[phase]])


def _numbers(ev: Episodes, prefix: str) -> dict:
    return {f"{prefix}return_mean": _mean(ev.returns), f"{prefix}return_std": float(np.std(ev.returns)),
            f"{prefix}success_rate": ev.success_rate, f"{prefix}returns": [float(r) for r in ev.returns]}


def _mean(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if len(x) else None


def _nanmean(x: np.ndarray) -> float | None:
    return float(np.nanmean(x)) if len(x) and not np.isnan(x).all() else None


def _timer(seconds: dict, bar, i: int, seed: int):
    @contextmanager
    def timed(phase: str):
        """Time a phase, and seed torch (dropout masks) from (seed, iteration, phase) so that a
        resumed run draws exactly what an uninterrupted one would."""
        bar.set_postfix_str(f"iteration {i}: {phase}")
        torch.manual_seed(int(_rng(seed, i, phase).integers(2**63 - 1)))
        start = time.perf_counter()
        yield
        seconds[phase] = time.perf_counter() - start
    return timed
