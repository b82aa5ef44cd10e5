"""The interactive loop: roll out, score, select, query, aggregate, fit, evaluate, record.

DAgger, random querying and DADAgger are this one loop with different selection rules.
Each iteration is committed to the run directory as a unit (``RunDir``); labels are durable as
soon as the expert returns them, and a resumed run re-uses them instead of asking again.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from dadagger.algorithm import evaluation, labelling, rules
from dadagger.algorithm.labelling import Labeller
from dadagger.algorithm.rollout import Driver, Episodes, expert_driver, run_episodes
from dadagger.algorithm.seeding import eval_seeds, rng, rollout_seeds, seed_torch
from dadagger.config import (
    EvalConfig,
    ExpertConfig,
    FitConfig,
    NetConfig,
    RuleConfig,
    RunConfig,
    ScoringConfig,
)
from dadagger.envs import make_env, warn_unless_reproducible
from dadagger.errors import UserError
from dadagger.faults import crash_point
from dadagger.interfaces.metric_sinks import open_sinks
from dadagger.interfaces.remote.initial import load_initial
from dadagger.learner.model import Learner, PastLearners
from dadagger.learner.policies import ModulePolicy
from dadagger.learner.training import fit
from dadagger.storage.data import SOURCES, DatasetStore
from dadagger.storage.rundir import RunDir
from dadagger.storage.runstate import FileEntry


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
            range(run_dir.state.next_iteration, cfg.iterations + 1),
            desc=str(out),
            disable=not progress,
            initial=run_dir.state.next_iteration,
            total=cfg.iterations + 1,
            unit="iter",
        )
        for i in bar:
            loop.iteration(i, bar)
        # after the loop, once each (a resumed run does again only what is missing or outdated)
        if cfg.test_episodes and evaluation.stale(
            run_dir.state, "test", loop.eval_cfg, cfg.iterations
        ):
            run_dir.finish("test", evaluation.final_test(loop))
        if cfg.oneshot and evaluation.stale(
            run_dir.state, "oneshot", loop.eval_cfg, cfg.iterations
        ):
            run_dir.finish("oneshot", evaluation.oneshot(loop))
        failed = False
        return RunResult(run_dir.path, list(run_dir.state.metrics), run_dir.state.best.iteration)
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
    """The loop of ``cfg`` in ``run_dir``, from its committed state (``run_dir.state``): it reads
    the loop's keys itself and hands each layer its part of ``cfg``."""

    def __init__(self, cfg: RunConfig, run_dir: RunDir, resume: bool) -> None:
        self.cfg, self.dir = cfg, run_dir
        self.fit_cfg, self.eval_cfg = cfg.part(FitConfig), cfg.part(EvalConfig)
        run_dir.open(cfg, resume=resume)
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
        # before the envs: its process loads meanwhile, and its module may register the env
        expert_cfg = cfg.part(ExpertConfig)
        started = labelling.start(expert_cfg, threads=cfg.threads, opened=self._opened)
        self.envs = [make_env(cfg.env, **_env_kwargs(cfg)) for _ in range(cfg.num_envs)]
        warn_unless_reproducible(cfg.env, cfg.eval_seed, **_env_kwargs(cfg))
        self.expert = Labeller.open(
            expert_cfg,
            run_dir.path,
            self.envs[0].action_space,
            started,
            run=cfg.to_dict(),
            make_env=lambda **kw: make_env(cfg.env, **{**_env_kwargs(cfg), **kw}),
            opened=self._opened,
        )
        self.rule = rules.from_config(cfg.part(RuleConfig))
        # torch's default seed differs per process: seed the first net (an empty start acts with it)
        seed_torch(cfg.seed, 0, "init")
        self.learner = self.new_learner()
        if (
            self.rule.needs_scores
            and cfg.uncertainty == "dropout"
            and isinstance(self.learner.net, ModulePolicy)
            and not self.learner.net.has_dropout
        ):
            raise UserError(
                f"--policy {cfg.policy!r}: the network has no nn.Dropout module with p > 0, so "
                "its dropout samples cannot disagree; add one, or use --uncertainty ensemble"
            )
        self.past_learners = PastLearners(
            self.new_learner,
            lambda j: run_dir.load_checkpoint(_committed(run_dir.state.checkpoint_of(j))),
        )
        self.store = DatasetStore(run_dir.dataset_path)
        run_dir.check_dataset(self.store)
        if run_dir.state.completed >= 0:
            weights = run_dir.load_checkpoint(run_dir.state.checkpoints[-1])
            self.learner.net.load_state_dict(weights)
            self.learner.fitted = True
        # last, so that nothing after it can fail and leave a sink open
        self.sinks = open_sinks(cfg.log, run_dir.path, cfg.to_dict(), list(run_dir.state.metrics))
        self._opened.callback(self.sinks.close)

    def iteration(self, i: int, bar) -> None:
        """Iteration ``i``, committed as a unit; each phase seeds torch for itself, and is timed."""
        phase, seconds = _phases(bar, i, self.cfg.seed)
        with phase("rollout"):
            eps = self.roll_out(i)
        with phase("score"):
            scores = self.score(i, eps)
            wanted = self.select(i, eps, scores)
            picked = np.sort(wanted)  # the expert and the dataset take them in time order
        with phase("query"):
            labels = self.query(i, eps, picked)
            self.aggregate(i, eps, picked, labels, scores)
        with phase("fit"):
            losses = self.fit(i)
        with phase("eval"):
            ev = self.evaluate(i)
        shots = self.shots(i, wanted)  # timed each, apart from the loop's phases
        self.record(i, eps, picked, scores, losses, ev, seconds, shots)

    def roll_out(self, i: int) -> Episodes:
        """The learner's ``rollout_episodes`` episodes; in iteration 0, the start set."""
        if i == 0:
            return self._start_set()
        return self.episodes(
            self.rollout_seeds(i, self.cfg.rollout_episodes),
            self.learner_drives,
            record=self.cfg.record_rollouts,
            options=self.cfg.rollout_reset_options or None,
        )

    def score(self, i: int, eps: Episodes) -> np.ndarray:
        """Each visited state's disagreement ``(N,)`` (M dropout masks, dropout on, or M members);
        NaN where the rule needs none, and for the start set."""
        if self.rule.needs_scores and i > 0:
            return self.learner.scores(eps.obs)
        return np.full(len(eps.obs), np.nan)

    def select(self, i: int, eps: Episodes, scores: np.ndarray) -> np.ndarray:
        """The positions in ``eps`` the expert is asked about, most wanted first: the rule's
        picks, cut to what is left of the label budget; in iteration 0, the whole start set."""
        if i == 0:
            return np.arange(len(eps.obs))
        context = rules.Context(
            iteration=i,
            episode=np.repeat(np.arange(len(eps.lengths)), eps.lengths),
            features=lambda: self.learner.features(eps.obs),
            labelled_features=lambda: self.learner.features(
                _spread_rows(self.store.columns["obs"], 20_000)
            ),
            past_scores=lambda: self.dir.past_scores(i),
            past_errors=lambda: self.past_learners.errors_before(
                i, self.store, self.learner.features
            ),
            action_change=lambda: self.past_learners.change(i, eps.obs, self.learner),
            episode_ends=lambda: _episode_ends(eps),
        )
        picked = self.rule.select(scores, context, rng(self.cfg.seed, i, "select"))
        if self.cfg.budget is not None:  # rows before this iteration: the last commit's
            picked = picked[: max(0, self.cfg.budget - self.dir.state.dataset_rows)]
        return picked

    def query(self, i: int, eps: Episodes, picked: np.ndarray) -> np.ndarray | None:
        """The expert's labels on the states ``picked`` (None: none picked). Each is bought once:
        labels bought before a crash cut this iteration short are the dataset's; the start set
        was labelled as it was driven (or loaded)."""
        if self._bought_before_a_crash():
            paid = self.store.rows_of_iteration(i)
            assert paid is not None  # RunDir.check_dataset: the rows beyond the commit are i's
            return paid["action"]
        if not len(picked):
            return None
        if i == 0:
            return eps.actions
        return self.expert.ask(i, eps, picked, self.rollout_seeds(i, self.cfg.rollout_episodes))

    def aggregate(
        self,
        i: int,
        eps: Episodes,
        picked: np.ndarray,
        labels: np.ndarray | None,
        scores: np.ndarray,
    ) -> None:
        """The labelled states join the dataset, with their provenance; with ``record_rollouts``
        the whole roll-out is saved first (a resumed iteration 0 rolls out nothing)."""
        if len(eps.obs):
            self.dir.record_rollouts(i, eps, picked, labels, scores)
        if labels is None or self._bought_before_a_crash():
            return
        self.dir.write_config()  # before the first paid labels: a directory with labels holds a run
        batch = {
            "obs": eps.obs[picked],
            "action": labels,
            "iteration": np.full(len(picked), i, np.int32),
            "score": scores[picked].astype(np.float64),
            "source": np.full(len(picked), SOURCES["initial" if i == 0 else "queried"], np.uint8),
        }
        if eps.expert_input is not None:
            batch["expert_input"] = eps.expert_input[picked]
        if (seconds := self.expert.label_seconds(i, len(picked))) is not None:
            batch["label_seconds"] = seconds
        self.store.append(**batch)

    def fit(self, i: int) -> tuple[float, float]:
        """The learner fitted on the whole dataset; its (train, validation) loss."""
        crash_point("fit")
        if not len(self.store):
            return np.nan, np.nan
        obs, actions = self.store.columns["obs"], self.store["action"]
        return fit(self.learner, obs, actions, self.fit_cfg, rng(self.cfg.seed, i, "fit"))

    def evaluate(self, i: int) -> Episodes:
        """The learner on the evaluation episodes, every ``eval_every`` iterations and at the
        last (else no episodes)."""
        evaluated = i % self.cfg.eval_every == 0 or i == self.cfg.iterations
        return self.episodes(eval_seeds(self.eval_cfg) if evaluated else (), self.learner_drives)

    def shots(self, i: int, wanted: np.ndarray) -> list[dict]:
        """The one-shot refits (``oneshot_labels``) at the label counts this iteration reached:
        each on the labels bought before it and the first of this iteration's in the order
        the rule ``wanted`` them (the dataset holds them in time order)."""
        before, after = self.dir.state.dataset_rows, len(self.store)
        due = [n for n in self.cfg.oneshot_labels if before < n <= after]
        if not due:
            return []
        # this iteration's dataset rows, most wanted first; the start set's in the order bought
        # (a resumed iteration 0 drives no start set again: ``wanted`` is empty there)
        ranked = before + (
            np.arange(after - before) if i == 0 else np.searchsorted(np.sort(wanted), wanted)
        )
        rows = np.concatenate([np.arange(before), ranked])
        return [evaluation.shot(self, rows[:n], i) for n in due]

    def record(
        self,
        i: int,
        eps: Episodes,
        picked: np.ndarray,
        scores: np.ndarray,
        losses: tuple[float, float],
        ev: Episodes,
        seconds: dict[str, float],
        shots: list[dict],
    ) -> None:
        """Iteration ``i``'s metrics row, committed with its checkpoint, scores and one-shot
        refits, then logged (only committed rows are)."""
        n_queries = len(self.store) - self.dir.state.dataset_rows  # the dataset's rows of i
        row = {
            "iteration": i,
            "visited_states": n_queries if i == 0 else len(eps.obs),  # iteration 0: expert drove
            "queries": n_queries,
            "cumulative_queries": self.dir.state.cumulative_queries + n_queries,
            "dataset_size": len(self.store),
            "eval_return_mean": _mean(ev.returns),
            "eval_return_std": float(np.std(ev.returns)) if len(ev.returns) else None,
            "eval_success_rate": ev.success_rate,
            "eval_episode_length": _mean(ev.lengths),
            "train_loss": losses[0],
            "val_loss": losses[1],
            "mean_score": _nanmean(scores),
            "selected_mean_score": _nanmean(scores[picked]),
            **self._missed(i, eps, picked),
            **{f"{k}_seconds": v for k, v in seconds.items()},
        }
        weights = self.learner.net.state_dict()
        self.dir.commit_iteration(
            row, scores=scores, weights=weights, store=self.store, shots=shots
        )
        self.sinks.write(row)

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

    def _bought_before_a_crash(self) -> bool:
        """Whether this iteration's labels are in the dataset already: the rows beyond the last
        commit, bought before a crash cut the iteration short."""
        return len(self.store) > self.dir.state.dataset_rows

    def _start_set(self) -> Episodes:
        """The start set: ``initial_episodes`` expert episodes, or the first ``initial_steps``
        expert-driven steps (one env, so the expert is asked about exactly those), within budget,
        or recorded demonstrations (``initial_data``); none if bought before a crash."""
        cfg, paid = self.cfg, self._bought_before_a_crash()
        if not paid and cfg.initial_data is not None:  # recorded demonstrations, not episodes
            return load_initial(
                cfg.initial_data,
                self.envs[0].observation_space,
                self.envs[0].action_space,
                expert_input=self.expert.uses_privileged,
            )
        steps = (
            0
            if (cfg.initial_steps is None and cfg.initial_episodes == 0) or self.expert.remote
            else cfg.initial_steps
        )
        if cfg.budget is not None:
            steps = cfg.budget if steps is None else min(steps, cfg.budget)
        if paid or steps == 0:
            return _no_episodes(self.envs[0])  # resumed, or empty start
        expert_drives = expert_driver(self.expert, self.expert.uses_privileged)
        if steps is None:
            seeds = self.rollout_seeds(0, cfg.initial_episodes)
            return self.episodes(seeds, expert_drives, record=cfg.record_rollouts)
        seeds = self.rollout_seeds(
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

    def new_learner(self) -> Learner:
        """A fresh learner of the run's network and scoring, for its envs."""
        obs_space, action_space = self.envs[0].observation_space, self.envs[0].action_space
        cfg = self.cfg
        return Learner(cfg.part(NetConfig), cfg.part(ScoringConfig), obs_space, action_space)

    def rollout_seeds(self, i: int, n: int) -> np.ndarray:
        """The reset seeds of iteration ``i``'s ``n`` roll-out episodes (iteration 0: the start
        set's)."""
        return rollout_seeds(self.eval_cfg, self.cfg.seed, i, n)

    def learner_drives(self, obs: np.ndarray, _: np.ndarray | None) -> np.ndarray:
        crash_point("drive")
        return self.learner.act(obs)

    def episodes(
        self,
        seeds: Iterable[int],
        driver: Driver,
        *,
        record: bool = False,
        options: dict | None = None,
    ) -> Episodes:
        """``driver``'s episodes from the reset ``seeds`` on the run's envs (none: no episodes);
        ``record``: with the per-step record of ``record_rollouts``."""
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


def _committed(entry: FileEntry | None) -> FileEntry:
    assert entry is not None  # every committed iteration's weights are in state.json
    return entry


def _episode_ends(eps: Episodes) -> rules.EpisodeEnds:
    """How each of the roll-out's episodes ended, as a rule sees it."""
    assert eps.terminated is not None and eps.truncated is not None  # played by run_episodes
    return rules.EpisodeEnds(
        terminated=eps.terminated,
        truncated=eps.truncated,
        success=np.array([np.nan if s is None else float(s) for s in eps.successes]),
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


def _mean(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if len(x) else None


def _nanmean(x: np.ndarray) -> float | None:
    return float(np.nanmean(x)) if len(x) and not np.isnan(x).all() else None


def _phases(bar, i: int, seed: int):
    """A ``phase(name)`` context for iteration ``i``'s phases, and the seconds each took."""
    seconds: dict[str, float] = {}

    @contextmanager
    def phase(name: str):
        """One phase of iteration ``i``: torch seeded for it (``seed_torch``), then timed."""
        bar.set_postfix_str(f"iteration {i}: {name}")
        seed_torch(seed, i, name)
        start = time.perf_counter()
        yield
        seconds[name] = time.perf_counter() - start

    return phase, seconds
