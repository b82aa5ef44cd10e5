"""The run configuration: one frozen dataclass, validated on construction, saved as config.json.

Every field's ``help`` is the documentation of the matching ``--option`` and config-file key.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_type_hints

import yaml

from dadagger.errors import UserError

METHODS = ("dadagger", "dagger", "random", "threshold")
UNCERTAINTIES = ("dropout", "ensemble")


def _f(default: Any, help: str, **kw: Any) -> Any:
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata={"help": help}, **kw)
    return field(default=default, metadata={"help": help}, **kw)


# Keys a resumed run may change: more iterations extend it without changing its past;
# test_episodes and oneshot only add results after its last iteration.
EXTENDABLE_KEYS = frozenset({"iterations", "test_episodes", "oneshot"})


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything a run depends on; a run is a pure function of this and its seed."""

    env: str = _f("dadagger/PointMass-v0", "Gymnasium environment id.")
    env_kwargs: dict = _f({}, "Keyword arguments for gymnasium.make.")
    expert: str = _f("point-mass", "Expert: a built-in name, package.module:attr, path/file.py:attr, sb3:PATH.zip or gaussian-pkl:PATH.")
    method: str = _f("dadagger", "Query rule: dadagger (top-alpha by disagreement), random (uniform alpha), dagger (all states), threshold (score >= --threshold).")
    uncertainty: str = _f("dropout", "Disagreement source: dropout (M masks of one net) or ensemble (M separately initialised nets).")
    members: int = _f(10, "M: dropout samples or ensemble members scored per state.")
    alpha: float = _f(0.1, "Fraction of visited states sent to the expert (dadagger, random); in (0, 1].")
    threshold: float | None = _f(None, "Absolute disagreement threshold for method=threshold.")
    disagreement: str = _f("auto", "auto (variance for regression, entropy of votes for classes), variance, or entropy.")
    iterations: int = _f(5, "Number of roll-out/query/fit iterations.")
    initial_episodes: int = _f(2, "Expert episodes labelled before the first iteration (0: empty start).")
    rollout_episodes: int = _f(2, "Learner episodes rolled out per iteration.")
    eval_episodes: int = _f(5, "Evaluation episodes per iteration (fixed seeds, separate from roll-outs).")
    eval_seed: int = _f(1_000_000, "First evaluation reset seed; episodes use eval_seed, eval_seed+1, ...")
    test_episodes: int = _f(0, "After the last iteration, evaluate the final policy (and the one-shot learner) on this many further unseen episodes, seeds eval_seed-K .. eval_seed-1; saved in test.json.")
    num_envs: int = _f(4, "Environments stepped together for batched inference.")
    max_episode_steps: int | None = _f(None, "Cap on episode length (None: the env's own limit).")
    act: str = _f("mean", "How the learner acts: mean (dropout off / ensemble mean) or sample (one dropout mask / member 0, as in the paper).")
    head: str = _f("auto", "auto (regression for Box, classes for Discrete), regression, or classification.")
    bins: int = _f(20, "Classes per action dimension when a Box action is classified.")
    hidden: list = _f([256, 128], "Hidden widths of the MLP, or of the CNN's fully connected head.")
    activation: str = _f("tanh", "MLP activation: tanh or relu (the CNN uses relu).")
    dropout: float = _f(0.1, "Dropout rate (active while training and scoring).")
    cnn_channels: list = _f([24, 36, 48, 64], "Channels of the CNN's 4x4 stride-2 convolutions.")
    normalize_obs: bool = _f(True, "Standardise vector observations by dataset statistics.")
    fit: str = _f("scratch", "Retrain from scratch each iteration, or finetune the previous weights.")
    epochs: int = _f(30, "Training epochs per iteration.")
    batch_size: int = _f(64, "Minibatch size.")
    lr: float = _f(1e-3, "Learning rate.")
    optimizer: str = _f("adam", "adam or sgd.")
    weight_decay: float = _f(0.0, "L2 weight decay.")
    class_weighting: bool = _f(False, "Weight the class loss by 1/(class count + 1), as the authors did.")
    val_fraction: float = _f(0.1, "Share of the dataset held out for validation (best epoch).")
    oneshot: bool = _f(False, "After the last iteration, fit a FRESH learner once on the final dataset and evaluate it (the paper's dataset-construction check); saved in oneshot.json.")
    expert_timeout: float = _f(600.0, "Seconds one expert batch may take before the run stops.")
    seed: int = _f(0, "Run seed; all randomness derives from it and the iteration.")
    threads: int = _f(1, "torch threads (1 per run lets N runs share N cores).")

    def __post_init__(self) -> None:
        _check_types(self)
        problems = list(_problems(self))
        if problems:
            raise UserError("invalid config: " + "; ".join(problems))

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> RunConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise UserError(f"{source}: unknown key(s) {', '.join(unknown)}")
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> RunConfig:
        return dataclasses.replace(self, **changes)


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a JSON, YAML or TOML config file into a dict (not yet validated)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"--config {path}: no such file")
    text = path.read_text()
    try:
        if path.suffix == ".json":
            data = json.loads(text)
        elif path.suffix == ".toml":
            data = tomllib.loads(text)
        else:
            data = yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as exc:
        raise UserError(f"--config {path}: cannot parse: {exc}") from None
    if not isinstance(data, dict):
        raise UserError(f"--config {path}: expected a mapping of option names to values")
    return data


def _check_types(cfg: RunConfig) -> None:
    hints = get_type_hints(RunConfig)
    for f in dataclasses.fields(cfg):
        value, hint = getattr(cfg, f.name), hints[f.name]
        allowed = tuple(getattr(hint, "__args__", ())) or (hint,)
        allowed = tuple(type(None) if a is None else a for a in allowed)
        if float in allowed and isinstance(value, int) and not isinstance(value, bool):
            object.__setattr__(cfg, f.name, float(value))
            continue
        if isinstance(value, bool) and bool not in allowed:
            raise UserError(f"invalid config: {f.name} must be {_name(allowed)}, got {value!r}")
        if not isinstance(value, allowed):
            raise UserError(f"invalid config: {f.name} must be {_name(allowed)}, got {value!r}")


def _name(types: tuple[type, ...]) -> str:
    return " or ".join("null" if t is type(None) else t.__name__ for t in types)


def _problems(c: RunConfig):
    if c.method not in METHODS:
        yield f"method must be one of {', '.join(METHODS)}, got {c.method!r}"
    if c.uncertainty not in UNCERTAINTIES:
        yield f"uncertainty must be dropout or ensemble, got {c.uncertainty!r}"
    if not (0.0 < c.alpha <= 1.0) or math.isnan(c.alpha):
        yield f"alpha must be in (0, 1], got {c.alpha}"
    if c.method in ("dadagger", "threshold") and c.members < 2:
        yield f"members (M) must be >= 2 to measure disagreement with {c.uncertainty}, got {c.members}"
    if c.method == "threshold" and c.threshold is None:
        yield "method=threshold needs --threshold"
    if c.uncertainty == "dropout" and c.method in ("dadagger", "threshold") and c.dropout <= 0:
        yield "dropout scoring needs dropout > 0 (or use uncertainty=ensemble)"
    if not 0.0 <= c.dropout < 1.0:
        yield f"dropout must be in [0, 1), got {c.dropout}"
    for name in ("iterations", "num_envs", "epochs", "batch_size", "bins", "threads"):
        if getattr(c, name) < 1:
            yield f"{name} must be >= 1, got {getattr(c, name)}"
    for name in ("initial_episodes", "rollout_episodes", "eval_episodes", "test_episodes"):
        if getattr(c, name) < 0:
            yield f"{name} must be >= 0, got {getattr(c, name)}"
    if c.rollout_episodes < 1:
        yield "rollout_episodes must be >= 1"
    if c.test_episodes > c.eval_seed:
        yield f"test_episodes ({c.test_episodes}) uses the seeds below eval_seed ({c.eval_seed}): lower it or raise eval_seed"
    if c.initial_episodes == 0 and c.iterations < 1:
        yield "an empty start needs at least one iteration"
    if c.disagreement not in ("auto", "variance", "entropy"):
        yield f"disagreement must be auto, variance or entropy, got {c.disagreement!r}"
    if c.act not in ("mean", "sample"):
        yield f"act must be mean or sample, got {c.act!r}"
    if c.head not in ("auto", "regression", "classification"):
        yield f"head must be auto, regression or classification, got {c.head!r}"
    if c.fit not in ("scratch", "finetune"):
        yield f"fit must be scratch or finetune, got {c.fit!r}"
    if c.optimizer not in ("adam", "sgd"):
        yield f"optimizer must be adam or sgd, got {c.optimizer!r}"
    if c.activation not in ("tanh", "relu"):
        yield f"activation must be tanh or relu, got {c.activation!r}"
    if not 0.0 <= c.val_fraction < 1.0:
        yield f"val_fraction must be in [0, 1), got {c.val_fraction}"
    if c.lr <= 0 or c.expert_timeout <= 0:
        yield "lr and expert_timeout must be > 0"
    if c.max_episode_steps is not None and c.max_episode_steps < 1:
        yield "max_episode_steps must be >= 1"
    if not all(isinstance(h, int) and h > 0 for h in c.hidden + c.cnn_channels):
        yield "hidden and cnn_channels must be lists of positive integers"
