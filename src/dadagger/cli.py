"""The command line: a thin layer over the library (``dadagger --help``).

User errors print one line (``error: ...``) and exit with code 2; no traceback.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from dadagger.config import EXTENDABLE_KEYS, RunConfig, load_config_file
from dadagger.errors import UserError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Query-efficient interactive imitation learning: DADAgger, DAgger, random querying.")
expert_app = typer.Typer(no_args_is_help=True, help="Inspect and measure experts.")
app.add_typer(expert_app, name="expert")

_FIELDS = {f.name: f for f in dataclasses.fields(RunConfig)}


def _help(name: str) -> str:
    f = _FIELDS[name]
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    return f"{f.metadata['help']} (default: {default})"


def _opt(name: str, flag: str | None = None) -> Any:
    return typer.Option(flag or "--" + name.replace("_", "-"), help=_help(name), show_default=False)


@app.command("run")
def run_cmd(
    env: Annotated[str | None, _opt("env")] = None,
    expert: Annotated[str | None, _opt("expert")] = None,
    method: Annotated[str | None, _opt("method")] = None,
    uncertainty: Annotated[str | None, _opt("uncertainty")] = None,
    members: Annotated[int | None, _opt("members")] = None,
    alpha: Annotated[float | None, _opt("alpha")] = None,
    threshold: Annotated[float | None, _opt("threshold")] = None,
    iterations: Annotated[int | None, _opt("iterations")] = None,
    initial_episodes: Annotated[int | None, _opt("initial_episodes")] = None,
    rollout_episodes: Annotated[int | None, _opt("rollout_episodes")] = None,
    eval_episodes: Annotated[int | None, _opt("eval_episodes")] = None,
    seed: Annotated[int | None, _opt("seed")] = None,
    out: Annotated[Path, typer.Option(help="Run directory (config.json, metrics.csv, dataset.h5, checkpoints/).")] = Path("runs/demo"),
    config: Annotated[Path | None, typer.Option(help="JSON, YAML or TOML file of config keys; options given here override it.")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="Any other config key as KEY=VALUE (value parsed as JSON, else text); repeatable. Keys: see `dadagger config-keys`.")] = None,
    resume: Annotated[bool, typer.Option(help="Continue the run in --out from its last completed iteration, with its saved config (--iterations may be raised to extend it).")] = False,
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
) -> None:
    """Run DADAgger (or DAgger / random querying) and write a run directory."""
    given = {k: v for k, v in locals().items() if k in _FIELDS and v is not None}
    given |= _parse_sets(set_ or [])
    cfg = _resolve_config(out, config, given, resume)
    from dadagger.loop import run

    result = run(cfg, out, resume=resume, progress=not quiet)
    last = result.metrics[-1] if result.metrics else {}
    typer.echo(f"{out}: {len(result.metrics)} iterations, {last.get('cumulative_queries')} expert queries, "
               f"final eval return {last.get('eval_return_mean')}, best iteration {result.best_iteration}")


def _resolve_config(out: Path, config: Path | None, given: dict[str, Any], resume: bool) -> RunConfig:
    saved = out / "config.json"
    if resume and saved.exists():
        base = json.loads(saved.read_text())
        changed = sorted(k for k, v in given.items() if base.get(k) != v and k not in EXTENDABLE_KEYS)
        if changed:
            raise UserError(f"--resume: {', '.join(changed)} differ from {saved}; a resumed run keeps its "
                            f"config (only {', '.join(sorted(EXTENDABLE_KEYS))} may change)")
        return RunConfig.from_dict({**base, **given}, source=str(saved))
    data = load_config_file(config) if config else {}
    return RunConfig.from_dict({**data, **given}, source=str(config) if config else "options")


def _parse_sets(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep:
            raise UserError(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key.replace("-", "_")] = json.loads(raw)
        except ValueError:
            out[key.replace("-", "_")] = raw
    return out


@app.command("config-keys")
def config_keys() -> None:
    """List every config key with its default and meaning."""
    for name in _FIELDS:
        typer.echo(f"{name}: {_help(name)}")


@expert_app.command("list")
def expert_list() -> None:
    """List the built-in experts."""
    from dadagger.experts import BUILTINS

    for name, (_, text) in BUILTINS.items():
        typer.echo(f"{name:18} {text}")


@expert_app.command("eval")
def expert_eval(
    env: Annotated[str, typer.Option(help="Gymnasium environment id.")],
    expert: Annotated[str, typer.Option(help=_FIELDS["expert"].metadata["help"])],
    episodes: Annotated[int, typer.Option(help="Number of episodes.")] = 10,
    seed: Annotated[int, typer.Option(help="First reset seed; episodes use seed, seed+1, ...")] = 0,
    num_envs: Annotated[int, typer.Option(help="Environments stepped together.")] = 4,
    env_kwargs: Annotated[str, typer.Option(help="JSON object of gymnasium.make keyword arguments, e.g. a preset's env_kwargs.")] = "{}",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Measure an expert alone: return mean/std and success rate over seeded episodes."""
    from dadagger.evaluation import evaluate_expert

    if episodes < 1:
        raise UserError("--episodes must be >= 1")
    try:
        kwargs = json.loads(env_kwargs)
    except ValueError as exc:
        raise UserError(f"--env-kwargs: not JSON ({exc})") from None
    if not isinstance(kwargs, dict):
        raise UserError("--env-kwargs: expected a JSON object")
    report = evaluate_expert(env, expert, episodes=episodes, seed=seed, num_envs=num_envs, env_kwargs=kwargs)
    if as_json:
        typer.echo(json.dumps(report))
    else:
        for key, value in report.items():
            typer.echo(f"{key}: {value}")


@app.command("verify")
def verify_cmd(run_dir: Annotated[Path, typer.Argument(help="A run directory.")]) -> None:
    """Check a run directory's integrity (dataset against metrics, checkpoint checksums)."""
    from dadagger.verify import verify

    problems = verify(run_dir)
    for problem in problems:
        typer.echo(f"problem: {problem}")
    if problems:
        raise typer.Exit(1)
    typer.echo(f"{run_dir}: consistent")


@app.command("sweep")
def sweep_cmd(
    sweep: Annotated[str | None, typer.Argument(help="A preset name (see --list) or a YAML/TOML sweep file.", show_default=False)] = None,
    out: Annotated[Path | None, typer.Option(help="Sweep directory: sweep.yaml and runs/<name>/; rerun the same command to resume.", show_default=False)] = None,
    backend: Annotated[str, typer.Option(help="local (a process pool here) or ray (tasks on a Ray cluster; --out must be on a filesystem every node sees).")] = "local",
    workers: Annotated[int | None, typer.Option(help="Runs at once (default: the CPU count; with ray, the cluster's CPUs).", show_default=False)] = None,
    ray_address: Annotated[str | None, typer.Option(help="Ray cluster to join, e.g. auto or ray://HOST:10001 (default: start a local Ray with --workers CPUs).", show_default=False)] = None,
    list_: Annotated[bool, typer.Option("--list", help="List the presets with their descriptions and exit.")] = False,
    only: Annotated[str | None, typer.Option(help="Run only the runs whose name matches this glob, e.g. 'dadagger-M10-*-s0'.", show_default=False)] = None,
    dry_run: Annotated[bool, typer.Option(help="Print the run names and exit; runs nothing.")] = False,
    quiet: Annotated[bool, typer.Option(help="No overall progress bar (run state lines stay).")] = False,
) -> None:
    """Run a grid of runs (finished runs skipped, unfinished ones resumed); exit 1 if any failed."""
    from dadagger.experiments import sweep as sweeps

    if list_:
        for name, text in sweeps.list_presets().items():
            typer.echo(f"{name:28} {text}")
        return
    if sweep is None:
        raise UserError("give a preset name or a sweep file (presets: dadagger sweep --list)")
    resolved = sweeps.load_sweep(sweep)
    if only is not None:
        resolved = dataclasses.replace(resolved, runs=[r for r in resolved.runs if fnmatch.fnmatchcase(r[0], only)])
        if not resolved.runs:
            raise UserError(f"--only {only!r}: no run of {sweep} matches (see --dry-run)")
    if dry_run:
        for name, _ in resolved.runs:
            typer.echo(name)
        return
    if out is None:
        raise UserError("--out DIR is required (the sweep directory)")
    outcome = sweeps.run_sweep(resolved, out, backend=backend, workers=workers,
                               ray_address=ray_address, progress=not quiet)
    typer.echo(f"{out}: {len(outcome.finished)} runs finished now, {len(outcome.skipped)} earlier, "
               f"{len(outcome.failed)} failed" + (f" ({', '.join(outcome.failed)})" if outcome.failed else ""))
    if outcome.failed:
        raise typer.Exit(1)


@app.command("report")
def report_cmd(
    sweep_dir: Annotated[Path, typer.Argument(help="A sweep directory written by `dadagger sweep`.", show_default=False)],
    expert_return: Annotated[float | None, typer.Option(help="Expert's return: a level line on the return plots and the '% of expert' column (default: report.expert_return in sweep.yaml).", show_default=False)] = None,
) -> None:
    """Write report.md, summary.csv and plots (return and success vs iteration and vs expert queries)."""
    from dadagger.experiments.report import write_report

    written = write_report(sweep_dir, expert_return=expert_return)
    typer.echo("wrote " + ", ".join(str(p) for p in written))


def main() -> None:
    try:
        app()
    except UserError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
