"""The interactive loop: roll out, score, select, query, aggregate, fit, evaluate, record.

DAgger, random querying and DADAgger are this one loop with different selection rules.
Each iteration is committed to the run directory as a unit; labels are durable as soon as the
expert returns them, and a resumed run re-uses them instead of asking again.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from dadagger import rules
from dadagger.atomic import atomic_write_json
from dadagger.config import RunConfig, resume_refusals
from dadagger.data import SOURCES, DatasetStore
from dadagger.envs import make_env, warn_unless_reproducible
from dadagger.errors import UserError
from dadagger.experts import CheckedExpert, load_expert, open_expert
from dadagger.faults import crash_point
from dadagger.learner import Learner
from dadagger.metric_sinks import open_sinks
from dadagger.remote.expert import RemoteExpert, is_remote
from dadagger.remote.initial import load_initial
from dadagger.rollout import Episodes, expert_driver, rollout_record, run_episodes
from dadagger.rundir import RunDir
from dadagger.training import fit

PHASES = {
    "rollout": 1,
    "select": 2,
    "fit": 3,
    "score": 4,
    "eval": 5,
    "query": 6,
    "test": 7,
    "init": 8,
}


@dataclass(frozen=True)
class RunResult:
    path: Path
    metrics: list[dict]
    best_iteration: int | None


def run(
    cfg: RunConfig,
    out: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    on_commit: Callable[[], None] | None = None,
) -> RunResult:
    """Run (or, with ``resume``, continue) the loop of ``cfg`` in the directory ``out``;
    ``on_commit()`` is called after each commit of ``out/state.json``."""
    run_dir, loop, failed = RunDir(out, on_commit=on_commit), None, True
    try:
        loop = Loop(cfg, run_dir, resume)
        bar = tqdm(
            range(loop.next_iteration, cfg.iterations + 1),
            desc=str(out),
            disable=not progress,
            initial=loop.next_iteration,
            total=cfg.iterations + 1,
            unit="iter",
        )
        for i in bar:
            loop.iteration(i, bar)
        if cfg.test_episodes and loop.stale("test"):
            loop.test()
        if cfg.oneshot and loop.stale("oneshot"):
            loop.oneshot()
        failed = False
        return RunResult(run_dir.path, loop.state["metrics"], loop.state["best"]["iteration"])
    finally:
        if loop is not None:
            loop.close()
        # a run that failed before recording anything (it never paid for labels) leaves nothing
        # behind (no empty directory)
        run_dir.close(
            remove_created=failed
            and not run_dir.config_path.exists()
            and not DatasetStore.exists(run_dir.dataset_path)
        )


class Loop:
    def __init__(self, cfg: RunConfig, run_dir: RunDir, resume: bool) -> None:
        self.cfg, self.dir = cfg, run_dir
        self.state = _restore(cfg, run_dir, resume)
        torch.set_num_threads(cfg.threads)
        self._opened = ExitStack()  # the expert's process, the metric sinks: closed by close()
        try:
            self._open(cfg, run_dir)
        except BaseException:
            self._opened.close()
            raise

    def close(self) -> None:
        self._opened.close()

    def _open(self, cfg: RunConfig, run_dir: RunDir) -> None:
        # remote:SPEC: SPEC is loaded (never called) for its env and inputs
        remote = is_remote(cfg.expert)
        template = (
            load_expert(cfg.expert.removeprefix("remote:"), trust_pickle=cfg.trust_pickle)
            if remote and cfg.expert != "remote"
            else None
        )
        # a child process, killed if it hangs; started first, so that its loading overlaps making
        # the envs (and a user's expert module, imported here too, may register the env)
        expert = (
            None
            if remote
            else open_expert(
                cfg.expert,
                timeout=cfg.expert_timeout,
                threads=cfg.threads,
                trust_pickle=cfg.trust_pickle,
            )
        )
        if expert is not None and hasattr(expert, "close"):
            self._opened.callback(expert.close)
        self.envs = [make_env(cfg.env, **_env_kwargs(cfg)) for _ in range(cfg.num_envs)]
        warn_unless_reproducible(cfg.env, cfg.eval_seed, **_env_kwargs(cfg))
        space = self.envs[0].action_space
        # a person labels, via dadagger serve
        self.remote = (
            RemoteExpert.open(
                run_dir.path,
                cfg,
                space,
                template=template,
                make_env=lambda **kw: make_env(cfg.env, **{**_env_kwargs(cfg), **kw}),
            )
            if remote
            else None
        )
        if self.remote:
            self._opened.callback(self.remote.close)
        labeller = self.remote or expert
        assert labeller is not None  # the remote expert, else the one opened above
        self.expert = CheckedExpert(labeller, space, spec=cfg.expert)
        self.rule = rules.from_config(cfg)
        # torch's default seed differs per process: seed the first net (an empty start acts with it)
        _seed_torch(cfg.seed, 0, "init")
        self.learner = Learner(cfg, self.envs[0].observation_space, space)
        self.store = DatasetStore(run_dir.dataset_path)
        self.next_iteration = self.state["completed"] + 1
        if self.state["completed"] >= 0:
            _check_prefix(self.store, self.state, run_dir)
            self.learner.net.load_state_dict(run_dir.load_checkpoint(self.state["checkpoints"][-1]))
            self.learner.fitted = True
        # last, so that nothing after it can fail and leave a sink open
        self.sinks = open_sinks(cfg.log, run_dir.path, cfg.to_dict(), self.state["metrics"])
        self._opened.callback(self.sinks.close)

    def iteration(self, i: int, bar) -> None:
        cfg, seconds = self.cfg, dict[str, float]()
        phase = _phases(seconds, bar, i, cfg.seed)
        paid = self._labels_of(i)  # labels bought before a crash in this iteration
        with phase("rollout"):
            eps = (
                self._initial_episodes(paid)
                if i == 0
                else self._episodes(
                    self._rollout_seeds(i),
                    self._learner_drives,
                    record=cfg.record_rollouts,
                    options=cfg.rollout_reset_options or None,
                )
            )
        with phase("score"):
            scores = (
                self.learner.scores(eps.obs)
                if self.rule.needs_scores and i > 0
                else np.full(len(eps.obs), np.nan)
            )
            picked = self._select(scores, eps, i) if i > 0 else np.arange(len(eps.obs))
        with phase("query"):
            if paid is None and len(picked):
                if self.remote and i > 0:  # what a person sees: the state, the frames around it
                    self.remote.describe(i, eps, picked, self._rollout_seeds(i))
                labels = (
                    eps.actions  # the start set was labelled as it was driven (or loaded)
                    if i == 0
                    else self.expert(eps.expert_inputs(self.expert.uses_privileged)[picked])
                )
                # the roll-outs before the labels: a resumed iteration 0 rolls out nothing
                self._record_rollouts(i, eps, picked, labels, scores)
                self._aggregate(eps, picked, labels, scores, i)
            elif len(eps.obs):
                self._record_rollouts(
                    i, eps, picked, None if paid is None else paid["action"], scores
                )
            bought = self._labels_of(i)
            n_queries = 0 if bought is None else len(bought["obs"])
            n_visited = n_queries if i == 0 else len(eps.obs)  # iteration 0: the expert drove
        with phase("fit"):
            crash_point("fit")
            train_loss, val_loss = (
                fit(
                    self.learner,
                    self.store.columns["obs"],
                    self.store["action"],
                    cfg,
                    _rng(cfg.seed, i, "fit"),
                )
                if len(self.store)
                else (np.nan, np.nan)
            )
        with phase("eval"):
            evaluated = i % cfg.eval_every == 0 or i == cfg.iterations
            ev = self._episodes(self._eval_seeds() if evaluated else (), self._learner_drives)
        self._commit(
            i,
            {
                "iteration": i,
                "visited_states": n_visited,
                "queries": n_queries,
                "cumulative_queries": sum(r["queries"] for r in self.state["metrics"]) + n_queries,
                "dataset_size": len(self.store),
                "eval_return_mean": _mean(ev.returns),
                "eval_return_std": float(np.std(ev.returns)) if len(ev.returns) else None,
                "eval_success_rate": ev.success_rate,
                "eval_episode_length": _mean(ev.lengths),
                "train_loss": train_loss,
                "val_loss": val_loss,
                "mean_score": _nanmean(scores),
                "selected_mean_score": _nanmean(scores[picked]),
                **self._missed(i, eps, picked),
                **{f"{k}_seconds": v for k, v in seconds.items()},
            },
            scores,
        )

    def _missed(self, i: int, eps: Episodes, picked: np.ndarray) -> dict:
        """The authors' failure mode, measured (``diagnose_missed``): of the visited states whose
        learner action the expert calls wrong, the share the rule did not select; and the share
        of the learner's total action error that the selected states hold (``error_capture``;
        a rule that picks at random holds about its share of the states, ``queries /
        visited_states``). The expert is asked about every visited state; those answers never
        enter the dataset or the learner and are counted apart (``diagnostic_queries``)."""
        if not self.cfg.diagnose_missed or i == 0 or not len(eps.obs):
            return {}
        inputs = eps.expert_inputs(self.expert.uses_privileged)
        answers = self.expert(inputs)
        wrong = self.learner.coding.wrong(eps.actions, answers, self.cfg.wrong_tolerance)
        missed = wrong.copy()
        missed[picked] = False
        error = self.learner.coding.error(eps.actions, answers)
        return {
            "wrong_share": float(wrong.mean()),
            "diagnostic_queries": len(inputs),
            "missed_wrong_share": float(missed.sum() / wrong.sum()) if wrong.any() else None,
            "error_capture": float(error[picked].sum() / error.sum()) if error.sum() > 0 else None,
        }

    def stale(self, name: str) -> bool:
        """Whether test.json / oneshot.json is missing, or from another final iteration or test
        episode count (a run extended, or resumed with another ``test_episodes``)."""
        record = self.state.get(name, {})
        tests = len(record.get("returns" if name == "test" else "test_returns", []))
        return record.get("iteration") != self.cfg.iterations or tests != self.cfg.test_episodes

    def test(self) -> None:
        """The final policy on ``test_episodes`` further unseen episodes (seeds below eval_seed)."""
        cfg, start = self.cfg, time.perf_counter()
        _seed_torch(cfg.seed, cfg.iterations, "test")
        ev = self._episodes(self._test_seeds(), self._learner_drives)
        self._finish(
            "test",
            {
                "iteration": cfg.iterations,
                **_numbers(ev, ""),
                "seconds": time.perf_counter() - start,
            },
        )

    def oneshot(self) -> None:
        """The paper's dataset-construction check: a fresh learner, fitted once on the final
        dataset, evaluated on the evaluation seeds (and on the test seeds, if any)."""
        cfg, start = self.cfg, time.perf_counter()
        _seed_torch(cfg.seed, cfg.iterations + 1, "rollout")  # its init
        fresh = Learner(cfg, self.envs[0].observation_space, self.envs[0].action_space)
        train_loss, val_loss = fit(
            fresh,
            self.store.columns["obs"],
            self.store["action"],
            cfg,
            _rng(cfg.seed, cfg.iterations + 1, "fit"),
        )
        _seed_torch(cfg.seed, cfg.iterations + 1, "eval")

        def drives(obs: np.ndarray, _: np.ndarray | None) -> np.ndarray:
            return fresh.act(obs)

        record = {
            "iteration": cfg.iterations,
            "dataset_size": len(self.store),
            "train_loss": train_loss,
            "val_loss": val_loss,
            **_numbers(self._episodes(self._eval_seeds(), drives), "eval_"),
        }
        if cfg.test_episodes:
            _seed_torch(cfg.seed, cfg.iterations + 1, "test")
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

    def _select(self, scores: np.ndarray, eps: Episodes, i: int) -> np.ndarray:
        """The rule's picks, cut to what is left of the label budget, in time order."""
        context = rules.Context(
            iteration=i,
            episode=np.repeat(np.arange(len(eps.lengths)), eps.lengths),
            features=lambda: self.learner.features(eps.obs),
            labelled_features=lambda: self.learner.features(
                _spread_rows(self.store.columns["obs"], 20_000)
            ),
            past_scores=lambda: self.dir.past_scores(self.state, i),
        )
        picked = self.rule.select(scores, context, _rng(self.cfg.seed, i, "select"))
        if self.cfg.budget is not None:  # rows before this iteration: the last commit's
            picked = picked[: max(0, self.cfg.budget - self.state["dataset_rows"])]
        return np.sort(picked)

    def _aggregate(
        self, eps: Episodes, picked: np.ndarray, labels: np.ndarray, scores: np.ndarray, i: int
    ) -> None:
        self._write_config()  # before the first paid labels: a directory with labels holds a run
        batch = {
            "obs": eps.obs[picked],
            "action": labels,
            "iteration": np.full(len(picked), i, np.int32),
            "score": scores[picked].astype(np.float64),
            "source": np.full(len(picked), SOURCES["initial" if i == 0 else "queried"], np.uint8),
        }
        if eps.expert_input is not None:
            batch["expert_input"] = eps.expert_input[picked]
        if self.remote:
            batch["label_seconds"] = self.remote.label_seconds(i, len(picked))
        self.store.append(**batch)

    def _labels_of(self, i: int) -> dict[str, np.ndarray] | None:
        return self.store.rows_of_iteration(i)

    def _initial_episodes(self, paid: dict | None) -> Episodes:
        """The start set: ``initial_episodes`` expert episodes, or the first ``initial_steps``
        expert-driven steps (one env, so the expert is asked about exactly those), within budget."""
        cfg = self.cfg
        if paid is None and cfg.initial_data is not None:  # recorded demonstrations, not episodes
            return load_initial(
                cfg.initial_data,
                self.envs[0].observation_space,
                self.envs[0].action_space,
                expert_input=self.expert.uses_privileged,
            )
        steps = (
            0
            if (cfg.initial_steps is None and cfg.initial_episodes == 0) or self.remote
            else cfg.initial_steps
        )
        if cfg.budget is not None:
            steps = cfg.budget if steps is None else min(steps, cfg.budget)
        if paid is not None or steps == 0:
            return _no_episodes(self.envs[0])  # resumed, or empty start

        expert_drives = expert_driver(self.expert, self.expert.uses_privileged)
        if steps is None:
            return self._episodes(
                self._rollout_seeds(0, cfg.initial_episodes),
                expert_drives,
                record=cfg.record_rollouts,
            )
        seeds = self._rollout_seeds(
            0, steps if cfg.initial_steps is not None else cfg.initial_episodes
        )
        return run_episodes(
            self.envs[:1],
            expert_drives,
            seeds,
            max_steps=steps,
            record_expert_input=self.expert.uses_privileged,
            record_steps=cfg.record_rollouts,
        )

    def _learner_drives(self, obs: np.ndarray, _: np.ndarray | None) -> np.ndarray:
        crash_point("drive")
        return self.learner.act(obs)

    def _episodes(
        self, seeds, driver, *, record: bool = False, options: dict | None = None
    ) -> Episodes:
        seeds = list(seeds)
        if not seeds:
            return _no_episodes(self.envs[0])
        return run_episodes(
            self.envs,
            driver,
            seeds,
            record_expert_input=self.expert.uses_privileged,
            record_steps=record,
            reset_options=options,
        )

    def _record_rollouts(
        self,
        i: int,
        eps: Episodes,
        picked: np.ndarray,
        labels: np.ndarray | None,
        scores: np.ndarray,
    ) -> None:
        """With ``record_rollouts``: iteration i's episodes and the expert's labels on them in
        rollouts/iter_NNNN.npz, committed (state["rollouts"]) with the iteration."""
        if (
            self.cfg.record_rollouts and eps.steps is not None
        ):  # None: --initial-data, nothing was played
            self.dir.save_rollouts(i, rollout_record(eps, picked, labels, scores))

    def _rollout_seeds(self, i: int, n: int | None = None) -> np.ndarray:
        low = self.cfg.eval_seed + self.cfg.eval_episodes  # disjoint from the evaluation seeds
        return _rng(self.cfg.seed, i, "rollout").integers(
            low, 2**31 - 1, size=n or self.cfg.rollout_episodes
        )

    def _write_config(self) -> None:
        if not self.dir.config_path.exists():  # written once the expert has answered well
            atomic_write_json(self.dir.config_path, self.cfg.to_dict())

    def _commit(self, i: int, row: dict, scores: np.ndarray) -> None:
        state = self.state
        if len(scores) and not np.isnan(scores).all():  # the calibrated rule's history
            state.setdefault("scores", []).append(
                {"iteration": i, **self.dir.save_array(f"scores_{i:04d}", scores)}
            )
        self._write_config()
        state["checkpoints"].append(
            self.dir.save_checkpoint(f"iter_{i:04d}", self.learner.net.state_dict())
        )
        state["metrics"].append(row)
        best = row["eval_return_mean"]
        if best is not None and (
            state["best"]["iteration"] is None or best >= state["best"]["eval_return_mean"]
        ):
            state["best"] = {
                "iteration": i,
                "eval_return_mean": best,
                **self.dir.save_checkpoint("best", self.learner.net.state_dict()),
            }
        if self.cfg.record_rollouts and (entry := self.dir.rollouts_entry(i)) is not None:
            state.setdefault("rollouts", []).append(entry)
        crash_point("commit")
        state.update(
            completed=i, dataset_rows=len(self.store), dataset_sha256=self.store.checksum()
        )
        self.dir.commit(state)
        self.sinks.write(row)  # after the commit: only committed rows are logged


def _restore(cfg: RunConfig, run_dir: RunDir, resume: bool) -> dict:
    saved = run_dir.read_state()
    if (run_dir.config_path.exists() or DatasetStore.exists(run_dir.dataset_path)) and not resume:
        raise UserError(
            f"{run_dir.path} already holds a run: pass --resume to continue it, or another --out"
        )
    if run_dir.config_path.exists():
        # through RunConfig, so keys added to it since the run started take their defaults
        old = RunConfig.from_dict(
            json.loads(run_dir.config_path.read_text()), str(run_dir.config_path)
        )
        refusals = resume_refusals(old, cfg, (saved or {}).get("completed", -1))
        if refusals:
            raise UserError(f"{run_dir.config_path}: " + "; ".join(refusals))
        if old != cfg:
            atomic_write_json(run_dir.config_path, cfg.to_dict())
    return saved or {
        "completed": -1,
        "metrics": [],
        "checkpoints": [],
        "dataset_rows": 0,
        "best": {"iteration": None, "eval_return_mean": None},
    }


def _check_prefix(store: DatasetStore, state: dict, run_dir: RunDir) -> None:
    # a segment changed after the last commit (a crash mid-append, a hand edit) is hashed again
    store.check_contents(newer_than=(run_dir.path / "state.json").stat().st_mtime)
    if not store.verify_prefix(state["dataset_rows"], state["dataset_sha256"]):
        raise UserError(
            f"{run_dir.dataset_path}: does not match state.json (damaged, or from another run)"
        )


def _spread_rows(column, limit: int) -> np.ndarray:
    """At most ``limit`` rows of a dataset column, evenly spaced (novelty against a large dataset
    stays cheap, and reads only those rows)."""
    n = len(column)
    return column.take(np.arange(n) if n <= limit else np.linspace(0, n - 1, limit).astype(int))


def _env_kwargs(cfg: RunConfig) -> dict:
    extra = {"max_episode_steps": cfg.max_episode_steps} if cfg.max_episode_steps else {}
    return {**cfg.env_kwargs, **extra}


def _no_episodes(env) -> Episodes:
    obs_space, act_space = env.observation_space, env.action_space
    return Episodes(
        np.empty((0, *obs_space.shape), obs_space.dtype),
        None,
        np.empty((0, *act_space.shape), act_space.dtype),
        np.empty(0),
        np.empty(0, int),
        [],
    )


def _rng(seed: int, iteration: int, phase: str) -> np.random.Generator:
    return np.random.default_rng([seed, iteration, PHASES[phase]])


def _numbers(ev: Episodes, prefix: str) -> dict:
    return {
        f"{prefix}return_mean": _mean(ev.returns),
        f"{prefix}return_std": float(np.std(ev.returns)),
        f"{prefix}success_rate": ev.success_rate,
        f"{prefix}returns": [float(r) for r in ev.returns],
    }


def _mean(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if len(x) else None


def _nanmean(x: np.ndarray) -> float | None:
    return float(np.nanmean(x)) if len(x) and not np.isnan(x).all() else None


def _seed_torch(seed: int, iteration: int, phase: str) -> None:
    """Seed torch (dropout masks, inits) from (seed, iteration, phase): a resumed run draws
    exactly what an uninterrupted one would."""
    torch.manual_seed(int(_rng(seed, iteration, phase).integers(2**63 - 1)))


def _phases(seconds: dict, bar, i: int, seed: int):
    @contextmanager
    def phase(name: str):
        """One phase of iteration ``i``: torch seeded for it (``_seed_torch``), then timed."""
        bar.set_postfix_str(f"iteration {i}: {name}")
        _seed_torch(seed, i, name)
        start = time.perf_counter()
        yield
        seconds[name] = time.perf_counter() - start

    return phase
