"""The run configuration: the flat keys of config files, ``--options`` and config.json, declared
in groups, one per layer that reads them, so that each layer is handed its group and nothing else.

- ``LoopConfig`` (``algorithm.loop``): the env, the iterations, the start set and budget, the
  roll-outs, the diagnostics, what is recorded and logged, the seed and threads;
- ``ExpertConfig`` (``algorithm.labelling``): who answers the queries, how long they may take;
- ``RuleConfig`` (``algorithm.rules``): the query rule and its parameters;
- ``ScoringConfig`` (``learner.model``): where disagreement comes from and how it is measured;
- ``NetConfig`` (``learner.model``): the network, its action head, how it acts, on which device;
- ``FitConfig`` (``learner.training``): how a fit trains, stops and normalises observations;
- ``EvalConfig`` (``algorithm.seeding``, ``algorithm.evaluation``): the evaluation and test
  episodes and their seeds, and the one-shot refits.

``RunConfig`` is all of them at once (it inherits every group): the user's one flat config,
validated on construction; ``cfg.part(FitConfig)`` is the group a layer is handed. Every field's
``help`` is the documentation of the matching ``--option`` and config-file key.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import UnionType
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import yaml

from dadagger.errors import UserError

LogSink = Literal["csv", "tensorboard", "wandb"]
LOG_SINKS: tuple[str, ...] = get_args(LogSink)
Uncertainty = Literal["dropout", "ensemble", "bootstrap"]
UNCERTAINTIES: tuple[str, ...] = get_args(Uncertainty)


def _f(default: Any, help: str, **kw: Any) -> Any:
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata={"help": help}, **kw)
    return field(default=default, metadata={"help": help}, **kw)


# Keys a resumed run may change: more iterations extend it without changing its past;
# test_episodes and oneshot only add results after its last iteration; log only says where the
# metrics are also sent (a sink added on resume gets the earlier iterations too).
EXTENDABLE_KEYS = frozenset({"iterations", "test_episodes", "oneshot", "log", "expert_timeout"})
# (expert_timeout only says how long to wait for an answer: a run stopped by a slow expert may
# resume with more patience.)


def resume_refusals(saved: RunConfig, new: RunConfig, completed: int = -1) -> list[str]:
    """Why the run saved with ``saved``, ``completed`` iterations committed, cannot go on with
    ``new`` (empty: it can). The one rule of the CLI, the loop and sweeps: only EXTENDABLE_KEYS
    may differ, and ``iterations`` may not fall below the iterations already completed."""
    old, cur = saved.to_dict(), new.to_dict()
    fixed = sorted(
        k for k in old.keys() | cur.keys() if old.get(k) != cur.get(k) and k not in EXTENDABLE_KEYS
    )
    refusals = []
    if fixed:
        refusals.append(
            f"{', '.join(fixed)} differ from the saved config; a resumed run keeps its config "
            f"(only {', '.join(sorted(EXTENDABLE_KEYS))} may change)"
        )
    if new.iterations < completed:
        refusals.append(f"iterations {new.iterations}: the run already completed {completed}")
    return refusals


@dataclass(frozen=True, kw_only=True)
class _Group:
    """A group of config keys, validated on construction: each value against its annotation,
    then the group's own checks (``_problems``), all of them in one one-line ``UserError``."""

    def __post_init__(self) -> None:
        _validate(self, [f.name for f in dataclasses.fields(self)])

    def _problems(self) -> Iterator[str]:
        """What is wrong with the group's values, one phrase naming the key each."""
        yield from ()


@dataclass(frozen=True, kw_only=True)
class LoopConfig(_Group):
    """The loop's own keys (``algorithm.loop``): the env, the iterations, the start set and
    budget, the roll-outs, the diagnostics, what is recorded and logged, the seed and threads."""

    env: str = _f("dadagger/PointMass-v0", "Gymnasium environment id.")
    env_kwargs: dict[str, Any] = _f({}, "Keyword arguments for gymnasium.make.")
    iterations: int = _f(
        5, "Number of roll-out/query/fit iterations after the start set's (0: behaviour cloning)."
    )
    initial_episodes: int = _f(
        2,
        "Expert episodes labelled before the first iteration (0: empty start); ignored when "
        "initial_steps is set.",
    )
    initial_steps: int | None = _f(
        None,
        "Start set: the first N expert-driven steps instead of initial_episodes whole episodes "
        "(0: empty start).",
    )
    initial_data: str | None = _f(
        None,
        "Start set from recorded demonstrations instead of expert-driven episodes: a run's "
        "dataset.h5 (or its directory) or a Parquet export; every row's obs, action (and "
        "expert_input) counts as a label of iteration 0. With expert=remote (a person through "
        "`dadagger serve`) iteration 0 is this or empty: initial_episodes and initial_steps are "
        "ignored.",
    )
    budget: int | None = _f(
        None,
        "Total expert labels of the run, start set included; every rule stops asking once it is "
        "spent (None: no limit).",
    )
    rollout_episodes: int = _f(2, "Learner episodes rolled out per iteration.")
    rollout_reset_options: dict[str, Any] = _f(
        {},
        "Gymnasium reset options of the roll-out episodes only (not the start set, evaluation "
        "or test episodes), e.g. start=random for dadagger/CarRacing-v0: each roll-out starts "
        "at a random point of its track.",
    )
    num_envs: int = _f(4, "Environments stepped together for batched inference.")
    max_episode_steps: int | None = _f(None, "Cap on episode length (None: the env's own limit).")
    diagnose_missed: bool = _f(
        False,
        "Measure the authors' failure mode each iteration: ask the expert (counted apart as "
        "diagnostic_queries, never stored or learnt from) about every visited state, and log the "
        "share of states the learner got wrong (wrong_share), of those the rule did not select "
        "(missed_wrong_share), and the share of the learner's total action error (distance to the "
        "expert's action in units of the action range) held by the selected states "
        "(error_capture; random querying holds about queries / visited_states).",
    )
    wrong_tolerance: float = _f(
        0.1,
        "For diagnose_missed: a learner action is wrong when it differs from the expert's by more "
        "than this fraction of the action range (Box) or is another class (Discrete).",
    )
    log: list[LogSink] = _f(
        [],
        "Where the per-iteration metrics go besides metrics.csv (always written): tensorboard "
        "(event files in RUN_DIR/tb/, step = cumulative expert queries), wandb (Weights & Biases, "
        "if installed); e.g. --log tensorboard, or log: [tensorboard] in a config file.",
    )
    record_rollouts: bool = _f(
        False,
        "Keep each iteration's roll-out episodes (observations, actions, rewards, ends, and the "
        "expert's label on the queried steps) in RUN_DIR/rollouts/, for `dadagger export --format "
        "minari` and `dadagger screen` (every rule's error capture replayed on them).",
    )
    seed: int = _f(0, "Run seed; all randomness derives from it and the iteration.")
    threads: int = _f(1, "torch threads (1 per run lets N runs share N cores).")

    def _problems(self) -> Iterator[str]:
        for name in ("initial_steps", "budget"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                yield f"{name} must be >= 0, got {getattr(self, name)}"
        if self.iterations < 0:
            yield (
                "iterations must be >= 0 (0: behaviour cloning on the start set), "
                f"got {self.iterations}"
            )
        for name in ("num_envs", "threads"):
            if getattr(self, name) < 1:
                yield f"{name} must be >= 1, got {getattr(self, name)}"
        for name in ("initial_episodes", "rollout_episodes"):
            if getattr(self, name) < 0:
                yield f"{name} must be >= 0, got {getattr(self, name)}"
        if self.rollout_episodes < 1:
            yield "rollout_episodes must be >= 1"
        empty = (
            self.initial_episodes == 0 if self.initial_steps is None else self.initial_steps == 0
        )
        if empty and self.iterations < 1:
            yield "an empty start needs at least one iteration"
        if not self.wrong_tolerance > 0:
            yield f"wrong_tolerance must be > 0, got {self.wrong_tolerance}"
        if self.seed < 0:
            yield f"seed must be >= 0, got {self.seed}"
        if self.max_episode_steps is not None and self.max_episode_steps < 1:
            yield "max_episode_steps must be >= 1"


@dataclass(frozen=True, kw_only=True)
class ExpertConfig(_Group):
    """Who answers the queries (``algorithm.labelling``): the expert, and how it is loaded."""

    expert: str = _f(
        "point-mass",
        "Expert: a built-in name, package.module:attr, path/file.py:attr, sb3:PATH.zip, "
        "gaussian-pkl:PATH, or remote (people label through `dadagger serve RUN_DIR`; remote:SPEC "
        "also imports the expert SPEC, never calling it, for its env registration and "
        "uses_privileged).",
    )
    expert_timeout: float = _f(
        600.0,
        "Seconds the expert may take to load or to answer one batch; it runs in a child process, "
        "killed when it takes longer, and the run stops (resumable).",
    )
    trust_pickle: bool = _f(
        False,
        "Load sb3: zips with Stable-Baselines3's own loader, which unpickles them (a crafted zip "
        "runs its code); without it the standard MLP policies are rebuilt from the zip's plain "
        "fields and tensors.",
    )

    def _problems(self) -> Iterator[str]:
        if self.expert_timeout <= 0:
            yield f"expert_timeout must be > 0, got {self.expert_timeout}"


@dataclass(frozen=True, kw_only=True)
class RuleConfig(_Group):
    """The query rule and its parameters (``algorithm.rules.from_config``)."""

    method: str = _f(
        "dadagger",
        "Query rule: a name from `dadagger methods` (dadagger, random, dagger, kcenter, ...) or a "
        "user's rule class as package.module:attr or path/file.py:attr.",
    )
    alpha: float = _f(
        0.1,
        "Fraction of visited states the rule sends to the expert (for calibrated: the target "
        "query rate); in (0, 1]. Rules that ignore it: see `dadagger methods`.",
    )
    threshold: float | None = _f(None, "Absolute disagreement threshold for method=threshold.")
    rule_kwargs: dict[str, Any] = _f(
        {},
        "The rule's own hyperparameters besides alpha and threshold: its constructor's arguments "
        "by name, e.g. --rule-kwargs window=3 (see `dadagger methods` for the built-in rules').",
    )

    def _problems(self) -> Iterator[str]:
        from dadagger.algorithm import (
            rules,  # the rule says what it needs; config never tests rule names
        )

        yield from rules.problems(self)
        if not (0.0 < self.alpha <= 1.0) or math.isnan(self.alpha):
            yield f"alpha must be in (0, 1], got {self.alpha}"


@dataclass(frozen=True, kw_only=True)
class ScoringConfig(_Group):
    """How the learner scores a state's disagreement (``learner.model``): the M predictions' source,
    their number, and the measure of their spread."""

    uncertainty: Uncertainty = _f(
        "dropout",
        "Disagreement source: dropout (M masks of one net), ensemble (M separately initialised "
        "nets, all fitted on the whole dataset) or bootstrap (M members, each fitted on its own "
        "resample of it).",
    )
    members: int = _f(10, "M: dropout samples or ensemble members scored per state.")
    disagreement: Literal["auto", "variance", "entropy"] = _f(
        "auto",
        "auto (variance for regression, entropy of votes for classes), variance, or entropy.",
    )

    def _problems(self) -> Iterator[str]:
        if self.members < 1:
            yield f"members must be >= 1, got {self.members}"


@dataclass(frozen=True, kw_only=True)
class NetConfig(_Group):
    """The learner's network (``learner.model``): its action head, its architecture (built-in,
    or the user's factory, which is handed this), how it acts, and the device it runs on."""

    act: Literal["mean", "sample"] = _f(
        "mean",
        "How the learner acts: mean (dropout off / ensemble mean) or sample (one dropout mask / "
        "member 0, as in the paper).",
    )
    head: Literal["auto", "regression", "classification"] = _f(
        "auto", "auto (regression for Box, classes for Discrete), regression, or classification."
    )
    bins: int = _f(20, "Classes per action dimension when a Box action is classified.")
    output: Literal["linear", "tanh"] = _f(
        "linear",
        "A regression head's output: linear (clipped to the action bounds when acting), or tanh "
        "scaled to the bounds (finite Box bounds only; the loss is then on the scaled values).",
    )
    policy: str | None = _f(
        None,
        "The learner's network: none for the built-in MLP (vector observations) or CNN (images), "
        "or a factory as package.module:attr or path/file.py:attr, called once per ensemble "
        "member as factory(obs_space, action_space, out_dim, cfg, **policy_kwargs) and returning "
        "a torch module from a preprocessed batch (B, D) or (B, C, H, W) in [0, 1] to "
        "(B, out_dim); see docs/writing-a-network.md.",
    )
    policy_kwargs: dict[str, Any] = _f(
        {},
        "Keyword arguments of the policy factory, e.g. --policy-kwargs width=64 (only with "
        "policy).",
    )
    hidden: list[int] | Literal["auto"] = _f(
        "auto",
        "Hidden widths of the MLP, or of the CNN's fully connected head (auto: 256-256-256 for "
        "the MLP, results/learner/; 256-128 for the CNN's head, whose recipe is not yet studied).",
    )
    activation: Literal["tanh", "relu"] = _f(
        "relu", "MLP activation: tanh or relu (the CNN uses relu)."
    )
    dropout: float = _f(0.1, "Dropout rate (active while training and scoring).")
    cnn_channels: list[int] = _f(
        [24, 36, 48, 64], "Channels of the CNN's 4x4 stride-2 convolutions."
    )
    device: Literal["auto", "cpu", "cuda", "mps"] = _f(
        "auto",
        "Where fitting, scoring and acting run: auto (cuda, else mps, else cpu), cpu, cuda or "
        "mps; on the CPU every choice gives the same run bitwise.",
    )

    def _problems(self) -> Iterator[str]:
        if not 0.0 <= self.dropout < 1.0:
            yield f"dropout must be in [0, 1), got {self.dropout}"
        if self.bins < 1:
            yield f"bins must be >= 1, got {self.bins}"
        if self.policy is not None and ":" not in self.policy:
            yield f"policy must be package.module:attr or path/file.py:attr, got {self.policy!r}"
        if self.policy_kwargs and self.policy is None:
            yield (
                "policy_kwargs are the arguments of a policy factory: the built-in networks take "
                "none"
            )
        for name in ("hidden", "cnn_channels"):
            value = getattr(self, name)
            if value != "auto" and not all(h > 0 for h in value):
                yield f"{name} must be a list of positive integers, got {value}"

    def widths(self, image: bool) -> list[int]:
        """``hidden`` for the built-in network of vector (``image`` False) or image
        observations, ``auto`` resolved."""
        if self.hidden != "auto":
            return self.hidden
        return [256, 128] if image else [256, 256, 256]


@dataclass(frozen=True, kw_only=True)
class FitConfig(_Group):
    """How the learner is fitted on the dataset (``learner.training.fit``)."""

    normalize_obs: bool = _f(True, "Standardise vector observations by dataset statistics.")
    fit: Literal["scratch", "finetune"] = _f(
        "scratch", "Retrain from scratch each iteration, or finetune the previous weights."
    )
    epochs: int | Literal["auto"] = _f(
        "auto",
        "Training epochs per iteration (a fresh net's, with fit=finetune); auto: as many as "
        "20,000 gradient steps take for vector observations (results/learner/), 30 for images, "
        "whose recipe is not yet studied.",
    )
    finetune_epochs: int | None = _f(
        None, "With fit=finetune: epochs of each warm-started fit after the first (None: epochs)."
    )
    patience: int | None = _f(
        None,
        "Stop a fit after this many epochs without a better validation loss; the best epoch's "
        "weights are kept (None: run every epoch).",
    )
    precision: Literal["fp32", "bf16"] = _f(
        "fp32",
        "Arithmetic of the fit's forward and backward passes: fp32, or bf16 autocast (fp32 "
        "weights and optimiser; faster for the CNN on CPUs with AMX, see results/bench.md; not "
        "bitwise equal to fp32).",
    )
    fit_steps: int | None = _f(
        None,
        "Gradient steps of a fit, whatever the dataset's size, in place of epochs: the fit's "
        "epochs become ceil(fit_steps / minibatches per epoch) (None: epochs; a warm-started "
        "fit with finetune_epochs set keeps those).",
    )
    batch_size: int = _f(64, "Minibatch size.")
    lr: float = _f(1e-3, "Learning rate.")
    lr_schedule: Literal["auto", "constant", "cosine"] = _f(
        "auto",
        "Learning rate over a fit's minibatches: constant, or cosine-annealed to 0 (auto: cosine "
        "for vector observations, results/learner/, constant for images).",
    )
    optimizer: Literal["adam", "sgd"] = _f("adam", "adam or sgd.")
    weight_decay: float = _f(0.0, "L2 weight decay.")
    class_weighting: bool = _f(
        False, "Weight the class loss by 1/(class count + 1), as the authors did."
    )
    val_fraction: float = _f(0.1, "Share of the dataset held out for validation (best epoch).")

    def _problems(self) -> Iterator[str]:
        for name in ("epochs", "batch_size"):
            if getattr(self, name) != "auto" and getattr(self, name) < 1:
                yield f"{name} must be >= 1, got {getattr(self, name)}"
        for name in ("finetune_epochs", "patience", "fit_steps"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                yield f"{name} must be >= 1 (or null), got {getattr(self, name)}"
        if not 0.0 <= self.val_fraction < 1.0:
            yield f"val_fraction must be in [0, 1), got {self.val_fraction}"
        if self.lr <= 0:
            yield f"lr must be > 0, got {self.lr}"
        if self.weight_decay < 0:
            yield f"weight_decay must be >= 0, got {self.weight_decay}"

    def epochs_of(self, batches: int, image: bool) -> int:
        """The epochs of a fresh fit of ``batches`` minibatches an epoch, for a network of
        vector (``image`` False) or image observations: by ``fit_steps`` if set, else
        ``epochs`` with ``auto`` resolved."""
        if self.fit_steps is not None:
            return math.ceil(self.fit_steps / batches)
        if self.epochs != "auto":
            return self.epochs
        return 30 if image else math.ceil(20_000 / batches)

    def schedule(self, image: bool) -> str:
        """``lr_schedule`` for a network of vector or image observations, ``auto`` resolved."""
        if self.lr_schedule != "auto":
            return self.lr_schedule
        return "constant" if image else "cosine"


@dataclass(frozen=True, kw_only=True)
class EvalConfig(_Group):
    """The evaluation and test episodes, their reset seeds, and the one-shot refits
    (``algorithm.seeding``, ``algorithm.evaluation``)."""

    eval_episodes: int = _f(
        5, "Evaluation episodes per iteration (fixed seeds, separate from roll-outs)."
    )
    eval_every: int = _f(
        1,
        "Evaluate iteration 0, every Nth iteration and the last; the others record no evaluation "
        "(best.pt is the best evaluated iterate).",
    )
    eval_seed: int = _f(
        1_000_000, "First evaluation reset seed; episodes use eval_seed, eval_seed+1, ..."
    )
    test_episodes: int = _f(
        0,
        "After the last iteration, evaluate the final policy (and the one-shot learner) on this "
        "many further unseen episodes, seeds eval_seed-K .. eval_seed-1; saved in test.json.",
    )
    oneshot: bool = _f(
        False,
        "After the last iteration, fit a FRESH learner once on the final dataset and evaluate it "
        "(the paper's dataset-construction check); saved in oneshot.json.",
    )
    oneshot_labels: list[int] = _f(
        [],
        "Label counts at which a FRESH learner is fitted once on the first that many labels "
        "the run bought (the start set, then each iteration's in the order its rule wanted "
        "them) and evaluated on the evaluation episodes: datasets compared at equal labels, "
        "whatever the refits before; saved in shots.json.",
    )

    def _problems(self) -> Iterator[str]:
        if self.eval_every < 1:
            yield f"eval_every must be >= 1, got {self.eval_every}"
        for name in ("eval_episodes", "test_episodes"):
            if getattr(self, name) < 0:
                yield f"{name} must be >= 0, got {getattr(self, name)}"
        if self.test_episodes > self.eval_seed:
            yield (
                f"test_episodes ({self.test_episodes}) uses the seeds below eval_seed "
                f"({self.eval_seed}): lower it or raise eval_seed"
            )
        if self.eval_seed < 0:
            yield f"eval_seed must be >= 0, got {self.eval_seed}"
        labels = self.oneshot_labels
        if any(n < 1 for n in labels) or labels != sorted(set(labels)):
            yield f"oneshot_labels must be increasing positive integers, got {labels}"


GROUPS: tuple[type[_Group], ...] = (
    LoopConfig,
    ExpertConfig,
    RuleConfig,
    ScoringConfig,
    NetConfig,
    FitConfig,
    EvalConfig,
)
G = TypeVar("G", bound=_Group)

# The flat keys in the order of --help, `dadagger config-keys`, to_dict and the tokens of sweep
# run names: the order of the config before it was grouped, kept so that no name changes.
KEYS: tuple[str, ...] = (
    *("env", "env_kwargs", "expert", "method", "uncertainty", "members", "alpha", "threshold"),
    *("rule_kwargs", "disagreement", "iterations", "initial_episodes", "initial_steps"),
    *("initial_data", "budget", "rollout_episodes", "rollout_reset_options", "eval_episodes"),
    *("eval_every", "eval_seed", "test_episodes", "num_envs", "max_episode_steps", "act", "head"),
    *("bins", "output", "policy", "policy_kwargs", "hidden", "activation", "dropout"),
    *("cnn_channels", "normalize_obs", "fit", "epochs", "finetune_epochs", "patience"),
    *("precision", "fit_steps", "batch_size", "lr", "lr_schedule", "optimizer", "weight_decay"),
    *("class_weighting", "val_fraction", "diagnose_missed", "wrong_tolerance", "oneshot"),
    *("oneshot_labels", "log", "record_rollouts", "expert_timeout", "trust_pickle", "seed"),
    *("threads", "device"),
)


@dataclass(frozen=True, kw_only=True, repr=False)
class RunConfig(
    LoopConfig, ExpertConfig, RuleConfig, ScoringConfig, NetConfig, FitConfig, EvalConfig
):
    """Everything a run depends on, every group's keys flat; a run is a pure function of this
    and its seed."""

    def __post_init__(self) -> None:
        _validate(self, KEYS)

    def _problems(self) -> Iterator[str]:
        """Each group's problems, then those of keys of two groups."""
        from dadagger.algorithm import rules

        for group in GROUPS:
            yield from group._problems(self)
        needs_scores = rules.rule_class(self.method).needs_scores
        if needs_scores and self.members < 2:
            yield (
                f"members (M) must be >= 2 to measure disagreement with {self.uncertainty}, "
                f"got {self.members}"
            )
        # (a user's network has its own dropout modules: the loop checks them)
        if needs_scores and self.uncertainty == "dropout" and self.dropout <= 0 and not self.policy:
            yield "dropout scoring needs dropout > 0 (or use uncertainty=ensemble)"
        if self.diagnose_missed and self.expert.startswith("remote"):
            yield (
                "diagnose_missed asks the expert about every visited state: it needs a "
                "programmatic expert, not remote"
            )

    def part(self, group: type[G]) -> G:
        """This config's keys of ``group`` (one of ``GROUPS``): what the layer that reads them
        is handed."""
        return group(**{f.name: getattr(self, f.name) for f in dataclasses.fields(group)})

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> RunConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise UserError(f"{source}: unknown key(s) {', '.join(unknown)}")
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        values = dataclasses.asdict(self)
        return {k: values[k] for k in KEYS}

    def __repr__(self) -> str:
        return f"RunConfig({', '.join(f'{k}={getattr(self, k)!r}' for k in KEYS)})"

    def replace(self, **changes: Any) -> RunConfig:
        return dataclasses.replace(self, **changes)


def _validate(cfg: _Group, names: Iterable[str]) -> None:
    """Raise the ``UserError`` of ``cfg``: the first value of ``names`` whose type is wrong, else
    every problem ``cfg._problems()`` finds (once each: a rule may repeat a check of alpha)."""
    _check_types(cfg, names)
    problems = list(dict.fromkeys(cfg._problems()))
    if problems:
        raise UserError("invalid config: " + "; ".join(problems))


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a JSON, YAML or TOML config file into a dict (not yet validated)."""
    return read_mapping_file(path, "--config")


def read_mapping_file(path: str | Path, label: str) -> dict[str, Any]:
    """The mapping in a JSON (``.json``), TOML (``.toml``) or YAML (anything else) file: the
    one reader of config and sweep files; errors start with ``label`` and the path."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{label} {path}: no such file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{label} {path}: cannot read: {exc}") from None
    return parse_mapping(text, path.suffix, f"{label} {path}")


def parse_mapping(text: str, suffix: str, where: str) -> dict[str, Any]:
    """Parse ``text`` by its file suffix; ``where`` names it in errors."""
    try:
        if suffix == ".json":
            data = json.loads(text)
        elif suffix == ".toml":
            data = tomllib.loads(text)
        else:
            data = yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as exc:
        raise UserError(f"{where}: cannot parse: {' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a mapping of keys to values, got {type(data).__name__}")
    return data


def _check_types(cfg: _Group, names: Iterable[str]) -> None:
    """Each value of ``names`` against its annotation: Literal choices, ``X | None``,
    ``list[int]``, finite floats (an int is accepted for a float and converted)."""
    hints = get_type_hints(type(cfg))
    for name in names:
        value, hint = getattr(cfg, name), hints[name]
        problem = type_problem(value, hint)
        if problem:
            raise UserError(f"invalid config: {name} must be {problem}, got {value!r}")
        if (
            float in hint_alternatives(hint)
            and isinstance(value, int)
            and not isinstance(value, bool)
        ):
            object.__setattr__(cfg, name, float(value))


def hint_alternatives(hint: Any) -> tuple[Any, ...]:
    """``int | None`` -> (int, NoneType); any other hint -> (hint,)."""
    return get_args(hint) if get_origin(hint) in (Union, UnionType) else (hint,)


def type_problem(value: Any, hint: Any) -> str | None:
    """What ``value`` must be to fit ``hint`` (a short phrase), or None if it fits."""
    options = hint_alternatives(hint)
    if any(_fits(value, option) for option in options):
        return None
    return " or ".join(_describe(option) for option in options)


def _fits(value: Any, hint: Any) -> bool:
    origin = get_origin(hint)
    if hint is type(None) or hint is None:
        return value is None
    if origin is Literal:
        return any(value == choice and type(value) is type(choice) for choice in get_args(hint))
    if hint is Any:
        return True
    if hint is float:
        return (
            isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        )
    if hint in (int, str, bool):
        return isinstance(value, hint) and (hint is bool or not isinstance(value, bool))
    if hint is list or origin is list:
        item = (get_args(hint) or (Any,))[0]
        return isinstance(value, list) and all(_fits(v, item) for v in value)
    if hint is dict or origin is dict:
        return isinstance(value, dict) and all(isinstance(k, str) for k in value)
    return isinstance(value, hint)


def _describe(hint: Any) -> str:
    origin = get_origin(hint)
    if hint is type(None) or hint is None:
        return "null"
    if origin is Literal:
        return "one of " + ", ".join(map(str, get_args(hint)))
    if hint is float:
        return "a finite number"
    if hint is list or origin is list:
        item = (get_args(hint) or (Any,))[0]
        return "a list" + ("" if item is Any else f" of {_describe(item)}")
    if hint is dict or origin is dict:
        return "a mapping"
    return getattr(hint, "__name__", str(hint))
