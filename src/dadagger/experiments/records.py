"""Run records of a sweep directory, its report settings per env, and the one grouping of runs
into configurations that the report, its figures and runs.csv share; what a configuration's rule
is comes from ``rules``, and how reports and ``dadagger methods`` name a rule, and which one the
benchmark recommends, is here.

A run record is a plain dict ``{name, path, config, metrics, test, oneshot, shots, status,
detail}``;
everything after ``read_sweep_dir`` is a pure function of such records.
"""

from __future__ import annotations

import contextlib
import csv
import inspect
import io
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import yaml

from dadagger.algorithm import rules
from dadagger.config import RunConfig
from dadagger.errors import UserError

# The reference every comparison uses (every visited state labelled), and the baseline that
# picks as many states without looking at them; both are rules of these names.
DAGGER, RANDOM = "dagger", "random"
PHASE_NAMES = ("rollout", "score", "query", "fit", "eval")
_INT_METRICS = {"iteration", "visited_states", "queries", "cumulative_queries", "dataset_size"}


# --- reading ----------------------------------------------------------------------------


def read_sweep_dir(sweep_dir: str | Path) -> tuple[dict, list[dict]]:
    """``(sweep.yaml as a dict or {}, runs)``; ``status`` of a run is one of finished, partial,
    not started, unreadable; ``test``/``oneshot`` its test.json/oneshot.json or None, ``shots``
    its shots.json (the one-shot refits at fixed label counts) or []; ``path``
    is under ``sweep_dir`` as given (relative stays relative)."""
    root = Path(sweep_dir)
    if not root.is_dir():
        raise UserError(f"report: {root} is not a directory")
    sweep_file = root / "sweep.yaml"
    meta = (yaml.safe_load(sweep_file.read_text()) or {}) if sweep_file.exists() else {}
    runs_dir = root / "runs" if (root / "runs").is_dir() else root
    expected = dict(meta.get("runs") or {})
    found = sorted(p.parent.name for p in runs_dir.glob("*/config.json"))
    names = list(expected) + [n for n in found if n not in expected]
    if not names:
        raise UserError(f"report: {root} holds no sweep.yaml and no run directories")
    return meta, [_read_run(runs_dir / name, name, expected.get(name)) for name in names]


def _read_run(path: Path, name: str, config: dict | None) -> dict:
    record: dict[str, Any] = {
        "name": name,
        "path": str(path),
        "config": config,
        "metrics": [],
        "test": None,
        "oneshot": None,
        "shots": [],
        "status": "not started",
        "detail": "",
    }
    try:
        if (path / "config.json").exists():
            record["config"] = json.loads((path / "config.json").read_text())
        if (path / "metrics.csv").exists():
            record["metrics"] = parse_metrics((path / "metrics.csv").read_text())
        for extra in ("test", "oneshot", "shots"):
            if (path / f"{extra}.json").exists():
                record[extra] = json.loads((path / f"{extra}.json").read_text())
    except (OSError, ValueError) as exc:
        return {**record, "status": "unreadable", "detail": str(exc)}
    if record["config"] is None:
        return {**record, "status": "unreadable", "detail": "no config.json"}
    # keys added to RunConfig since the run started take their defaults, as on resume; a config
    # from a newer version is grouped as it is
    with contextlib.suppress(UserError, TypeError):
        record["config"] = RunConfig.from_dict(record["config"]).to_dict()
    return {**record, **run_status(record["config"], record["metrics"])}


def parse_metrics(text: str) -> list[dict]:
    """metrics.csv text -> rows of ints/floats (None where empty)."""
    rows = []
    for row in csv.DictReader(io.StringIO(text)):
        rows.append(
            {
                k: None if v in ("", None) else (int(v) if k in _INT_METRICS else float(v))
                for k, v in row.items()
            }
        )
    return rows


def run_status(config: dict, metrics: list[dict]) -> dict:
    """``{status, detail}``: finished when metrics reach iteration ``config['iterations']``."""
    total = config["iterations"] + 1
    if metrics and metrics[-1]["iteration"] == config["iterations"] and len(metrics) == total:
        return {"status": "finished", "detail": ""}
    if metrics:
        return {"status": "partial", "detail": f"{len(metrics)} of {total} iterations"}
    return {"status": "not started", "detail": ""}


def varying_keys(runs: list[dict]) -> list[str]:
    """The config keys (env, method and seed aside) whose value differs between the runs, in
    config order: the columns that tell runs.csv's and curves.csv's rows apart."""
    configs = [r["config"] for r in runs if r["config"]]
    keys = list(dict.fromkeys(k for c in configs for k in c))
    return [
        k
        for k in keys
        if k not in ("env", "method", "seed")
        and len({json.dumps(c.get(k), sort_keys=True) for c in configs}) > 1
    ]


# --- sweep.yaml's report settings ------------------------------------------------------


def per_env(value: Any, envs: list[str], what: str) -> dict[str, float]:
    """``report.<what>`` of sweep.yaml (or the CLI's value) per env: one number for a one-env
    sweep, or a mapping ``{env_id: number}`` (``null``: unknown for that env)."""
    if value is None:
        return {}
    if isinstance(value, dict):  # an env given as null: not known (yet)
        bad = {
            k: v
            for k, v in value.items()
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)))
        }
        if bad:
            raise UserError(f"report.{what}: not numbers: {bad}")
        return {str(k): float(v) for k, v in value.items() if v is not None}
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"report.{what}: a number or a mapping {{env_id: number}}, got {value!r}")
    if len(envs) > 1:
        raise UserError(
            f"report.{what}: one number for a sweep of {len(envs)} envs "
            f"({', '.join(envs)}); give a mapping {{env_id: number}}"
        )
    return {env: float(value) for env in envs}


# --- rules of configurations: their names, and the benchmark's recommendation ------------

# Marked from one environment of the label-efficiency benchmark (results/label-efficiency/
# README.md; 5 seeds, an unpaired test uncorrected for its many comparisons): its area under
# return against labels is above random querying's on HalfCheetah at every alpha, the only rule's
# area above random's anywhere there, and within the noise on Hopper and Car Racing. On final
# return other rules differ from random too (dadagger above on Hopper at alpha 0.05, below at
# 0.1). Building a Car Racing dataset from empty it is the worst rule
# (results/car-racing-empty-start/). Issue #21's benchmark v2 is to decide it with a corrected,
# paired test.
RECOMMENDED = "kcenter"


class _StandIn(rules.Rule):
    """A user's rule that cannot be imported here, for grouping and naming its runs."""

    name = "(not importable here)"
    params: ClassVar[dict[str, inspect.Parameter]] = {}

    @classmethod
    def parameters(cls) -> dict[str, inspect.Parameter]:
        return cls.params

    def _select(self, scores: Any, context: Any, rng: Any) -> Any:
        raise NotImplementedError(self.name)


def rule_of(config: dict) -> type[rules.Rule]:
    """The config's rule class (``rules.rule_class``); a user's rule that cannot be imported here
    stands in as one that scores, with the parameters its config gives: the selection keys set
    to a non-neutral value, and ``rule_kwargs``."""
    try:
        return rules.rule_class(config["method"])
    except UserError:
        given = [k for k, v in rules.SELECTION_KEYS.items() if config.get(k, v) != v]
        given += list(config.get("rule_kwargs") or {})
        params = {k: inspect.Parameter(k, inspect.Parameter.KEYWORD_ONLY) for k in given}
        namespace = {"name": config["method"], "description": "(not importable here)"}
        return type("StandIn", (_StandIn,), {**namespace, "params": params})


def rule_label(config: dict) -> str:
    """A short human name of the configuration's rule and its parameters, e.g. ``dadagger M=10
    α=0.1`` or ``last-states window=3``."""
    rule = rule_of(config)
    parts = [rule.name]
    if issubclass(rule, _StandIn):  # what it reads is not known here
        return rule.name
    if rules.uses(rule, "members", config.get("uncertainty", "dropout")) and rule.needs_scores:
        parts.append(f"M={config['members']}")
    own = config.get("rule_kwargs") or {}
    for k in rule.parameters():
        value = config.get(k) if k in rules.SELECTION_KEYS else own.get(k)
        if value is not None:
            parts.append(f"{'α' if k == 'alpha' else k}={_shown(value)}")
    return " ".join(parts)


def _shown(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return value if isinstance(value, str) else json.dumps(value)


def describe_rule(method: str) -> dict[str, Any]:
    """One rule as `dadagger methods --json` lists it: the keys it reads are its parameters,
    and the scoring keys if it scores."""
    rule = rules.rule_class(method)
    keys = [*rule.parameters(), *(rules.SCORING_KEYS if rule.needs_scores else ())]
    return {
        "name": method,
        "description": rule.description,
        "keys": keys,
        "needs_scores": rule.needs_scores,
        "recommended": method == RECOMMENDED,
    }


def is_reference(config: dict) -> bool:
    return config["method"] == DAGGER


def has_start_set(config: dict) -> bool:
    """Whether iteration 0 labels a start set (expert episodes or steps, or recorded data)."""
    steps = config.get("initial_steps")
    return (
        bool(config.get("initial_data"))
        or (steps if steps is not None else config["initial_episodes"]) > 0
    )


def normalised(config: dict) -> dict:
    """``config`` with the keys its rule ignores at the values a sweep gives them
    (``rules.neutral``), so configurations that differ only there are one."""
    return {**config, **rules.neutral(rule_of(config), config.get("uncertainty", "dropout"))}


def group_key(config: dict) -> str:
    """What identifies a configuration: its normalised config without the seed."""
    return json.dumps({k: v for k, v in normalised(config).items() if k != "seed"}, sort_keys=True)


def counterpart_key(config: dict, method: str) -> str:
    """The grouping key of the configuration that differs from ``config`` only in its rule
    being ``method``: DAgger's or random querying's at the same alpha, the comparisons' pairs."""
    return group_key({**config, "method": method})


# --- the grouping -----------------------------------------------------------------------


def configuration_label(name: str) -> str:
    """A run name without its seed token: ``dadagger-M10-a0.1-s3`` -> ``dadagger-M10-a0.1``."""
    return re.sub(r"-s\d+$", "", name)


@dataclass(frozen=True)
class Configuration:
    """The finished runs of one config, seeds aside. ``label``: the run name without its seed;
    ``name``: the rule's human name (``rule_label``); ``rule``: the rule class."""

    key: str
    label: str
    config: dict
    runs: tuple[dict, ...]

    @property
    def rule(self) -> type[rules.Rule]:
        return rule_of(self.config)

    @property
    def name(self) -> str:
        return rule_label(self.config)

    @property
    def env(self) -> str:
        return self.config["env"]

    @property
    def reference(self) -> bool:
        return is_reference(self.config)


def configurations(runs: list[dict]) -> list[Configuration]:
    """The finished runs grouped by their config without the seed, in report order: by env,
    then rules that score disagreement, rules that do not, DAgger last; then M, alpha, threshold."""
    groups: dict[str, list[dict]] = {}
    for run in runs:
        if run["status"] == "finished":
            groups.setdefault(group_key(run["config"]), []).append(run)
    out = [
        Configuration(
            key,
            configuration_label(g[0]["name"]),
            normalised(g[0]["config"]),
            tuple(sorted(g, key=lambda r: r["config"]["seed"])),
        )
        for key, g in groups.items()
    ]
    return sorted(out, key=order)


def order(c: Configuration) -> tuple:
    cfg, rule = c.config, c.rule

    def num(x: float | None) -> tuple:
        return (x is None, x or 0.0)

    return (
        c.env,
        c.reference,
        not rule.needs_scores,
        rule.name,
        cfg["members"],
        num(cfg.get("alpha")),
        num(cfg.get("threshold")),
        c.label,
    )


def display_names(confs: list[Configuration]) -> dict[str, str]:
    """Configuration key -> the rule's human name where it is unique among ``confs``, else the
    configuration label (which names every key that varies)."""
    names = [c.name for c in confs]
    return {c.key: c.name if names.count(c.name) == 1 else c.label for c in confs}
