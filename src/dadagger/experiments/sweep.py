"""Sweeps: a grid of run configs expanded from a YAML/TOML file, named, and run by a backend.

The sweep file is data and its expansion a pure function; the runner only hands each run to the
engine (``dadagger.algorithm.loop.run``, which resumes) on a local process pool or as Ray tasks.

A sweep file::

    description: one line for `dadagger sweep --list`
    base: {env: dadagger/PointMass-v0, expert: point-mass, iterations: 2}   # RunConfig keys
    grid:                                  # blocks; each is the cartesian product of its lists
      - {method: [dadagger], members: [10, 25], alpha: [0.1, 0.2, 0.4]}
      - {method: [random], alpha: [0.1, 0.2, 0.4]}
      - {method: [dagger]}
    seeds: [0, 1, 2, 3, 4]                 # every configuration of every block, once per seed
    report: {expert_return: 900.0}         # optional, read by `dadagger report`; per env in a
                                           # multi-env sweep ({env_id: return}), label_horizon too

A scalar in a block is a one-value list; a list-valued key (``hidden``) needs a list of lists.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from dadagger.algorithm.rules import neutral, rule_class
from dadagger.children import die_with_parent
from dadagger.config import RunConfig, parse_mapping, read_mapping_file, resume_refusals
from dadagger.errors import UserError
from dadagger.experiments.task import run_one
from dadagger.storage.atomic import atomic_write_bytes
from dadagger.storage.runstate import RunState

SWEEP_KEYS = ("description", "base", "grid", "seeds", "report")
ABBREVIATIONS = {
    "members": "M",
    "alpha": "a",
    "threshold": "t",
    "seed": "s",
    "rollout_reset_options": "",  # {start: random} -> startrandom
    "rule_kwargs": "",  # {window: 3} -> window3
    "policy_kwargs": "",  # {width: 64} -> width64
}
BUSY = "another dadagger process"  # RunDir's message when a run directory is locked


@dataclass(frozen=True)
class Sweep:
    """A resolved sweep: ``runs`` is the ordered list of ``(run_name, RunConfig)``."""

    source: str
    description: str
    base: dict
    grid: list
    seeds: list
    report: dict
    runs: list[tuple[str, RunConfig]] = field(repr=False)
    command: str = ""  # what runs it, before --out (default: dadagger sweep SOURCE)


# --- presets and files ----------------------------------------------------------------------


def _presets_dir():
    return resources.files("dadagger") / "presets"


def list_presets() -> dict[str, str]:
    """Preset name -> its one-line description."""
    out = {}
    for entry in sorted(_presets_dir().iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            data = parse_mapping(entry.read_text(), ".yaml", f"preset {entry.name}")
            out[entry.name.removesuffix(".yaml")] = str(data.get("description", "")).strip()
    return out


def load_sweep(name_or_path: str | Path) -> Sweep:
    """A preset by name (``dadagger sweep --list``) or a YAML/TOML/JSON sweep file (read by the
    config files' reader, ``config.read_mapping_file``)."""
    spec = str(name_or_path)
    preset = _presets_dir() / f"{spec}.yaml"
    if "/" not in spec and preset.is_file():
        return parse_sweep(
            parse_mapping(preset.read_text(), ".yaml", f"preset {spec}"), source=spec
        )
    if not Path(spec).is_file():
        raise UserError(
            f"sweep {spec!r}: neither a preset ({', '.join(list_presets())}) nor an existing file"
        )
    return parse_sweep(read_mapping_file(spec, "sweep"), source=spec)


def parse_sweep(data: Any, source: str = "sweep") -> Sweep:
    """Validate a sweep mapping and expand it (pure)."""
    if not isinstance(data, dict):
        raise UserError(f"{source}: a sweep file is a mapping with keys {', '.join(SWEEP_KEYS)}")
    unknown = sorted(set(data) - set(SWEEP_KEYS) - {"runs", "command"})  # sweep.yaml adds these
    if unknown:
        raise UserError(
            f"{source}: unknown key(s) {', '.join(unknown)} (expected {', '.join(SWEEP_KEYS)})"
        )
    base, grid = data.get("base") or {}, data.get("grid") or [{}]
    grid = [grid] if isinstance(grid, dict) else grid
    seeds, report = data.get("seeds", [0]), data.get("report") or {}
    if not isinstance(base, dict) or not isinstance(grid, list) or not isinstance(report, dict):
        raise UserError(f"{source}: base and report must be mappings, grid a list of mappings")
    seeds = seeds if isinstance(seeds, list) else [seeds]
    runs = expand(base, grid, seeds, source=source)
    return Sweep(
        source=source,
        description=str(data.get("description", "")).strip(),
        base=base,
        grid=grid,
        seeds=seeds,
        report=report,
        runs=runs,
    )


# --- expansion and naming (pure) ------------------------------------------------------------


def expand(
    base: dict,
    grid: list[dict],
    seeds: list[int],
    *,
    source: str = "sweep",
) -> list[tuple[str, RunConfig]]:
    """All ``(run_name, RunConfig)`` of a grid, seed-major (every configuration of seed 0 first,
    so a sweep cut short still compares all configurations), duplicates removed.

    Examples:
        >>> runs = expand({"iterations": 1}, [{"method": ["dadagger"], "alpha": [0.1, 0.2]},
        ...                                   {"method": ["dagger"], "alpha": [0.1, 0.2]}], [0])
        >>> [name for name, _ in runs]
        ['dadagger-a0.1-s0', 'dadagger-a0.2-s0', 'dagger-s0']
    """
    if "seed" in base or any("seed" in b for b in grid if isinstance(b, dict)):
        raise UserError(f"{source}: give seeds as the top-level `seeds:` list, not a config key")
    if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise UserError(f"{source}: seeds must be a non-empty list of integers, got {seeds!r}")
    configs, key_order = [], list(base)
    for b, block in enumerate(grid, 1):
        if not isinstance(block, dict):
            raise UserError(f"{source}: grid block {b} must be a mapping of config keys to lists")
        values = {k: v if isinstance(v, list) else [v] for k, v in block.items()}
        if any(len(v) == 0 for v in values.values()):
            raise UserError(f"{source}: grid block {b} has an empty list of values")
        key_order += [k for k in block if k not in key_order]
        for combo in itertools.product(*values.values()):
            configs.append((b, {**base, **dict(zip(values, combo, strict=True))}))
    runs, seen = [], set()
    for seed in seeds:
        for b, data in configs:
            cfg = RunConfig.from_dict({**data, "seed": seed}, source=f"{source}: grid block {b}")
            cfg = normalise(cfg)
            key = _canonical(cfg.to_dict())
            if key not in seen:
                seen.add(key)
                runs.append(cfg)
    return list(zip(run_names(runs, key_order), runs, strict=True))


def normalise(cfg: RunConfig) -> RunConfig:
    """Give the keys a config's rule ignores one fixed value (``rules.neutral``), so configs that
    differ only there collapse: DAgger labels everything (alpha=1); a rule that never scores
    dropout masks has M=1 (an ensemble's M is its size, which shapes the policy)."""
    return cfg.replace(**neutral(rule_class(cfg.method), cfg.uncertainty))


def irrelevant_keys(cfg: RunConfig) -> set[str]:
    """Keys ``normalise`` fixes for this config's rule (left out of its run name)."""
    return set(neutral(rule_class(cfg.method), cfg.uncertainty))


def run_names(configs: list[RunConfig], key_order: list[str] | None = None) -> list[str]:
    """``<rule name>-<token per varying key>-s<seed>``: a token for each key that matters to the
    run's method and varies among the configs it matters to; raises if two configs share a name."""
    dicts = [c.to_dict() for c in configs]
    fields = list(dicts[0]) if dicts else []
    first = [k for k in key_order or [] if k in fields]
    order = first + [k for k in fields if k not in first]
    skips = [irrelevant_keys(c) for c in configs]
    varying = [
        k
        for k in order
        if k not in ("method", "seed")
        and len({_canonical(d[k]) for d, skip in zip(dicts, skips, strict=True) if k not in skip})
        > 1
    ]
    if "env" in varying:  # a multi-env sweep: keys that only follow the env are named by it
        varying = ["env"] + [
            k for k in varying if k != "env" and _varies_within_env(k, dicts, skips)
        ]
    names = []
    for cfg, d, skip in zip(configs, dicts, skips, strict=True):
        rule = rule_class(cfg.method).name  # a user's rule by its name, not its file's path
        tokens = [rule, *(_token(k, d[k]) for k in varying if k not in skip), f"s{cfg.seed}"]
        names.append("-".join(_safe(t) for t in tokens))
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise UserError(
            f"run names are not unique: {', '.join(dupes)} (configs that differ only "
            "in characters a file name cannot hold?)"
        )
    return names


def _varies_within_env(key: str, dicts: list[dict], skips: list[set[str]]) -> bool:
    values: dict[str, set[str]] = {}
    for d, skip in zip(dicts, skips, strict=True):
        if key not in skip:
            values.setdefault(d["env"], set()).add(_canonical(d[key]))
    return any(len(v) > 1 for v in values.values())


def _token(key: str, value: Any) -> str:
    if key == "env":  # HalfCheetah-v5, dadagger/CarRacing-v0 -> CarRacing-v0
        return str(value).rpartition("/")[2]
    if isinstance(value, float):
        text = f"{value:g}"
    elif isinstance(value, list):
        text = "x".join(str(v) for v in value)
    elif isinstance(value, dict):
        text = "_".join(f"{k}{v}" for k, v in sorted(value.items())) or "none"
    else:
        text = str(value)
    if key == "uncertainty":
        return text
    return ABBREVIATIONS.get(key, key) + text


def _safe(token: str) -> str:
    return re.sub(r"[^A-Za-z0-9.+_-]+", "_", token).strip("_.-") or "_"


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


# --- the sweep directory --------------------------------------------------------------------


def write_sweep_file(sweep: Sweep, out: Path) -> None:
    """``out/sweep.yaml``: the sweep as given plus every resolved run config. Refuses a
    directory whose runs of the same name have configs they could not resume with
    (``config.resume_refusals``: more iterations, test episodes, ... are fine)."""
    from dadagger.storage.rundir import check_dir_path

    check_dir_path(out, "--out")
    path = out / "sweep.yaml"
    runs = {name: cfg.to_dict() for name, cfg in sweep.runs}
    old = (read_mapping_file(path, "sweep").get("runs") or {}) if path.exists() else {}
    for name, cfg in sweep.runs:
        prev = saved_config(out / "runs" / name)
        if prev is None and old.get(name):
            prev = RunConfig.from_dict(old[name], f"{path}: run {name}")  # new keys: defaults
        refusals = (
            resume_refusals(prev, cfg, completed_iteration(out / "runs" / name)) if prev else []
        )
        if refusals:
            raise UserError(
                f"{out}: run {name} exists with another config ({'; '.join(refusals)}); "
                "use another --out for a changed sweep"
            )
    runs = {**{k: v for k, v in old.items() if k not in runs}, **runs}  # keep earlier runs listed
    data = {
        "description": sweep.description,
        "command": f"{sweep.command or f'dadagger sweep {sweep.source}'} --out {out}",
        "base": sweep.base,
        "grid": sweep.grid,
        "seeds": sweep.seeds,
        "report": sweep.report,
        "runs": runs,
    }
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(
            f"--out {out}: cannot create the sweep directory ({exc.strerror})"
        ) from None
    atomic_write_bytes(path, yaml.safe_dump(data, sort_keys=False).encode())


def saved_config(path: Path) -> RunConfig | None:
    """The config a run directory was started with (None: not started)."""
    saved = path / "config.json"
    if not saved.is_file():
        return None
    try:
        return RunConfig.from_dict(json.loads(saved.read_text()), str(saved))
    except ValueError as exc:
        raise UserError(f"{saved}: damaged ({exc})") from None


def _finished_with(path: Path, cfg: RunConfig) -> bool:
    try:
        return saved_config(path) == cfg
    except UserError:  # damaged: queued, and its run reports it
        return False


def completed_iteration(path: Path) -> int:
    """Last committed iteration of the run in ``path`` (-1: none, or unreadable state)."""
    return RunState.completed_in(path)


# --- running --------------------------------------------------------------------------------


@dataclass
class SweepOutcome:
    finished: list[str] = field(default_factory=list)  # by this call
    skipped: list[str] = field(default_factory=list)  # finished before
    failed: dict[str, str] = field(default_factory=dict)  # name -> error


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> SweepOutcome:
    """Run every unfinished run of ``sweep`` in ``out/runs/<name>`` (resuming partial ones);
    one ``log`` line per run state change; a failed run is reported and the rest go on."""
    from tqdm.auto import tqdm

    if backend not in ("local", "ray"):
        raise UserError(f"--backend must be local or ray, got {backend!r}")
    if workers is not None and workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    out = Path(out)
    write_sweep_file(sweep, out)
    outcome, todo = SweepOutcome(), deque[tuple[str, RunConfig, int]]()
    bar = tqdm(
        total=len(sweep.runs),
        unit="run",
        desc="sweep",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    say = log or (lambda line: bar.write(line, file=sys.stderr))
    for name, cfg in sweep.runs:
        done = completed_iteration(out / "runs" / name)
        # finished with this very config; a changed extendable key (test_episodes, ...) resumes it
        if done >= cfg.iterations and _finished_with(out / "runs" / name, cfg):
            outcome.skipped.append(name)
            say(f"{name}: finished earlier, skipped")
        else:
            todo.append((name, cfg, done))
            say(f"{name}: queued" + (f" (resumes after iteration {done})" if done >= 0 else ""))
    bar.update(len(outcome.skipped))
    if todo:
        engine = _engine(backend, workers, ray_address)
        try:
            engine.prepare(out, say)
            _drive(engine, todo, out, outcome, say, bar)
        except KeyboardInterrupt:
            raise UserError(
                "interrupted; committed iterations are kept: run the same command again to resume"
            ) from None
        finally:
            engine.close()
    bar.close()
    return outcome


def _engine(backend: str, workers: int | None, ray_address: str | None):
    if backend == "local":
        return _LocalBackend(workers)
    from dadagger.experiments.ray_backend import RayBackend

    return RayBackend(workers, ray_address)


def _drive(engine, todo: deque, out: Path, outcome: SweepOutcome, say, bar) -> None:
    # At most `engine.slots` runs in flight, so "started" means started, not merely enqueued.
    in_flight: dict[Any, tuple[str, RunConfig, float]] = {}
    lost: dict[str, int] = {}
    while todo or in_flight:
        while todo and len(in_flight) < engine.slots:
            name, cfg, _ = todo.popleft()
            handle = engine.submit(cfg.to_dict(), str((out / "runs" / name).resolve()))
            in_flight[handle] = (name, cfg, time.monotonic())
            say(f"{name}: started")
        for handle in engine.wait(list(in_flight)):
            name, cfg, start = in_flight.pop(handle)
            result = engine.result(handle)
            if result.get("lost") and lost.get(name, 0) < engine.retries:
                lost[name] = lost.get(name, 0) + 1
                done = completed_iteration(out / "runs" / name)
                say(f"{name}: {result['error']}; resumes after iteration {done}, elsewhere")
                todo.appendleft((name, cfg, done))
                continue
            if result["ok"]:
                outcome.finished.append(name)
                say(
                    f"{name}: finished in {time.monotonic() - start:.0f} s, {result['queries']} "
                    f"expert queries, final eval return {_fmt(result['return'])}"
                )
                (out / "errors" / f"{name}.log").unlink(missing_ok=True)
            else:
                outcome.failed[name] = result["error"]
                say(f"{name}: failed: {_describe(name, result, out)}")
            bar.update(1)


def _describe(name: str, result: dict, out: Path) -> str:
    if BUSY in result["error"]:
        return f"{result['error']} (counted as failed for now; rerun the sweep once it is free)"
    if result.get("traceback"):
        log = out / "errors" / f"{name}.log"
        log.parent.mkdir(exist_ok=True)
        log.write_text(result["traceback"])
        return f"{result['error']} (traceback in {log})"
    return result["error"]


def _fmt(x: float | None) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4g}"


class _LocalBackend:
    retries = 0  # a worker that died (killed, out of memory) would die again

    def __init__(self, workers: int | None) -> None:
        self.slots = workers or os.cpu_count() or 1
        self._pool_of: dict = {}  # future -> the pool that ran it
        self._make_pool()

    def _make_pool(self) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(
            self.slots,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=die_with_parent,  # else a killed sweep's worker holds its run's lock
            initargs=(os.getpid(),),
        )

    def submit(self, cfg_dict: dict, path: str):
        from concurrent.futures.process import BrokenProcessPool

        try:
            future = self.pool.submit(run_one, cfg_dict, path)
        except BrokenProcessPool:  # broken before its in-flight runs were reported
            self._make_pool()
            future = self.pool.submit(run_one, cfg_dict, path)
        self._pool_of[future] = self.pool
        return future

    def wait(self, handles: list) -> list:
        from concurrent.futures import FIRST_COMPLETED, wait

        return list(wait(handles, return_when=FIRST_COMPLETED).done)

    def result(self, handle) -> dict:
        from concurrent.futures.process import BrokenProcessPool

        pool = self._pool_of.pop(handle)
        try:
            return handle.result()
        except BrokenProcessPool:  # a worker died (killed, out of memory): a new pool goes on
            if pool is self.pool:
                pool.shutdown(wait=False)
                self._make_pool()
            return {
                "ok": False,
                "error": "a worker process of the pool died (killed, or out of "
                "memory?); run the sweep again to resume this run",
            }

    def prepare(self, out: Path, say: Callable[[str], None]) -> None:
        """Local workers share this machine's filesystem."""

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
