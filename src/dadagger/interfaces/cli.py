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

from dadagger.config import EXTENDABLE_KEYS, RunConfig, load_config_file, resume_refusals
from dadagger.errors import UserError
from dadagger.interfaces import flags

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain help, as every command's (flags.ConfigCommand)
    help="Query-efficient interactive imitation learning: DADAgger, DAgger, random querying.",
)
expert_app = typer.Typer(
    no_args_is_help=True, rich_markup_mode=None, help="Inspect and measure experts."
)
app.add_typer(expert_app, name="expert")

_FIELDS = flags.FIELDS
_help = flags.help_of
_CONFIG_PANEL = "Config keys (also the keys of a --config file)"
_BACKENDS = ("local", "ray")  # experiments.sweep.run_sweep's (it checks them for library callers)
_EXPORT_FORMATS = ("parquet", "minari")


@app.command("run", cls=flags.ConfigCommand)
@flags.config_options(panel=_CONFIG_PANEL)
def run_cmd(
    ctx: typer.Context,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            metavar="DIR",
            rich_help_panel="Run",
            help="Run directory (config.json, metrics.csv, dataset, checkpoints/).",
        ),
    ] = Path("runs/demo"),
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            metavar="FILE",
            show_default=False,
            rich_help_panel="Run",
            help="JSON, YAML or TOML file of config keys; flags given here win over it.",
        ),
    ] = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help=(
                "Continue the run in --out from its last completed iteration, with its saved "
                f"config (only {', '.join(sorted(EXTENDABLE_KEYS))} may change; --iterations "
                "extends it)."
            ),
            rich_help_panel="Run",
        ),
    ] = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", help="No progress bar.", rich_help_panel="Run")
    ] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", hidden=True, help="Retired: each key is its own flag."),
    ] = None,
    **keys: Any,
) -> None:
    """Run DADAgger (or DAgger / random querying) and write a run directory.

    Every config key is a flag (choices and defaults below); --config FILE sets keys from a
    file and the flags given here win over it.
    """
    if set_:
        raise UserError(flags.retired_set(set_))
    cfg = _resolve_config(out, config, flags.given(ctx, keys), resume)
    from dadagger.algorithm.loop import run

    result = run(cfg, out, resume=resume, progress=not quiet)
    last = result.metrics[-1] if result.metrics else {}
    typer.echo(
        f"{out}: {len(result.metrics)} iterations, {last.get('cumulative_queries')} expert "
        f"queries, final eval return {last.get('eval_return_mean')}, "
        f"best iteration {result.best_iteration}"
    )


def _resolve_config(
    out: Path, config: Path | None, given: dict[str, Any], resume: bool
) -> RunConfig:
    """The run's config: --config's keys, then the flags; a resumed run starts from its saved
    config, and only the keys that may change on resume may differ from it."""
    from dadagger.storage.rundir import check_dir_path

    check_dir_path(out, "--out")
    data = load_config_file(config) if config else {}
    source = f"--config {config}" if config else "options"
    saved = out / "config.json"
    if resume and saved.is_file():
        try:
            base = RunConfig.from_dict(json.loads(saved.read_text()), source=str(saved))
        except ValueError as exc:
            raise UserError(f"{saved}: damaged ({exc})") from None
        cfg = _composed({**base.to_dict(), **data, **given}, data, source)
        refusals = resume_refusals(base, cfg)
        if refusals:
            raise UserError(f"--resume: {'; '.join(refusals)} ({saved})")
        return cfg
    if resume and not _holds_labels(out):
        raise UserError(
            f"--resume: {out} holds no run to resume (no {saved.name}); "
            "leave out --resume to start one"
        )
    return _composed({**data, **given}, data, source)


def _composed(keys: dict[str, Any], data: dict[str, Any], source: str) -> RunConfig:
    """The config of ``keys``; a bad value that --config's keys (``data``) give on their own
    is reported with the file's name (one a flag gives, without it)."""
    try:
        return RunConfig.from_dict(keys, source=source)
    except UserError as exc:
        if data and not str(exc).startswith(source):
            try:
                RunConfig.from_dict(data, source=source)
            except UserError as alone:
                if str(alone) == str(exc):
                    raise UserError(f"{source}: {exc}") from None
        raise


def _holds_labels(out: Path) -> bool:
    """Labels without a config.json: a run of an older version that crashed in iteration 0."""
    from dadagger.storage.data import DatasetStore

    return out.is_dir() and DatasetStore.exists(out / "dataset")


@app.command("config-keys", cls=flags.ConfigCommand)
def config_keys() -> None:
    """List every config key with its default and meaning."""
    for name in _FIELDS:
        typer.echo(f"{name}: {_help(name)}")


@expert_app.command("list", cls=flags.ConfigCommand)
def expert_list() -> None:
    """List the built-in experts."""
    from dadagger.experts import BUILTINS

    for name, (_, text) in BUILTINS.items():
        typer.echo(f"{name:18} {text}")


@expert_app.command("eval", cls=flags.ConfigCommand)
@flags.config_options(("env", "expert", "env_kwargs", "num_envs", "expert_timeout", "trust_pickle"))
def expert_eval(
    episodes: Annotated[int, typer.Option(metavar="INT", help="Number of episodes.")] = 10,
    seed: Annotated[
        int,
        typer.Option(metavar="INT", help="First reset seed; episodes use seed, seed+1, ..."),
    ] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    **keys: Any,
) -> None:
    """Measure an expert alone: return mean/std and success rate over seeded episodes (the env
    and expert options are `dadagger run`'s, with its defaults)."""
    from dadagger.algorithm.evaluation import evaluate_expert

    if episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {episodes}")
    cfg = RunConfig.from_dict(keys, source="options")  # the checks of `dadagger run`
    report = evaluate_expert(
        cfg.env,
        cfg.expert,
        episodes=episodes,
        seed=seed,
        num_envs=cfg.num_envs,
        env_kwargs=cfg.env_kwargs,
        timeout=cfg.expert_timeout,
        trust_pickle=cfg.trust_pickle,
    )
    if as_json:
        typer.echo(json.dumps(report))
    else:
        for key, value in report.items():
            typer.echo(f"{key}: {value}")


@app.command("demo", cls=flags.ConfigCommand)
def demo_cmd(
    out: Annotated[
        Path, typer.Option(help="Sweep directory of the demo (rerun to resume).")
    ] = Path("runs/demo"),
    workers: Annotated[int, typer.Option(help="Runs at once.")] = 2,
    seeds: Annotated[
        str,
        typer.Option(
            help="Seeds per rule: N (seeds 0..N-1), a range A-B (inclusive) or a list A,B,...",
        ),
    ] = "3",
    methods: Annotated[
        str,
        typer.Option(
            help="Comma-separated rules to run (default: the recommended rule, random, dagger).",
        ),
    ] = "",
) -> None:
    """In about a minute: the recommended rule, random querying and DAgger on dadagger/Corridor-v0
    from a 120-label start set; prints labels against return per rule (means over seeds) and
    writes report.md and the plots (label_efficiency.png: return against labels)."""
    from dadagger.experiments.demo import DEFAULT_METHODS, parse_seeds, run_demo

    if workers < 1:
        raise UserError("--workers must be >= 1")
    chosen = tuple(m.strip() for m in methods.split(",") if m.strip()) or DEFAULT_METHODS
    run_demo(out, workers=workers, seeds=parse_seeds(seeds), echo=typer.echo, methods=chosen)


@app.command("methods", cls=flags.ConfigCommand)
def methods_cmd(
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON list.")] = False,
) -> None:
    """List the query rules (--method): name, what it selects, the keys it reads."""
    from dadagger.algorithm.rules import RULES
    from dadagger.experiments.records import describe_rule

    listed = [describe_rule(name) for name in RULES]
    if as_json:
        typer.echo(json.dumps(listed))
        return
    for d in listed:
        mark = "  (recommended)" if d["recommended"] else ""
        keys = ", ".join(d["keys"]) or "-"
        typer.echo(f"{d['name']:19} {d['description']}{mark}\n{'':19} keys: {keys}")


@app.command("serve", cls=flags.ConfigCommand)
def serve_cmd(
    run_dir: Annotated[
        Path,
        typer.Argument(
            help=(
                "The run directory of a `dadagger run --expert remote` (before, during or after "
                "the run)."
            )
        ),
    ],
    host: Annotated[
        str,
        typer.Option(
            help="Address to listen on; 0.0.0.0 lets other machines (a tablet) reach the page."
        ),
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port (0: any free one).")] = 8765,
    new_token: Annotated[
        bool,
        typer.Option(
            "--new-token", help="A new access token instead of the one in RUN_DIR/serve.json."
        ),
    ] = False,
    labeller: Annotated[
        list[str] | None,
        typer.Option(
            help="A labeller's name: their own token and address (kept in "
            "RUN_DIR/labellers.json); repeat for several."
        ),
    ] = None,
    revoke: Annotated[
        list[str] | None,
        typer.Option(help="Remove a labeller's token (refused from the next request) and exit."),
    ] = None,
    report: Annotated[
        bool,
        typer.Option("--report", help="Print labels and median seconds per labeller, and exit."),
    ] = False,
    certfile: Annotated[
        Path | None, typer.Option(help="Serve HTTPS with this certificate (PEM).")
    ] = None,
    keyfile: Annotated[
        Path | None, typer.Option(help="The certificate's private key (PEM), if not in it.")
    ] = None,
) -> None:
    """Serve the labelling page and the JSON API of a remote-expert run; prints the URL with its
    token."""
    from dadagger.interfaces.remote.server import labeller_report, revoke_labellers, serve

    if revoke:
        unknown = revoke_labellers(run_dir, revoke)
        if unknown:
            raise UserError(f"--revoke: no labeller {', '.join(unknown)}")
        typer.echo(f"revoked: {', '.join(revoke)}")
        return
    if report:
        typer.echo(labeller_report(run_dir))
        return
    serve(
        run_dir,
        host=host,
        port=port,
        new_token=new_token,
        labellers=labeller or [],
        certfile=certfile,
        keyfile=keyfile,
    )


@app.command("verify", cls=flags.ConfigCommand)
def verify_cmd(run_dir: Annotated[Path, typer.Argument(help="A run directory.")]) -> None:
    """Check a run directory's integrity (dataset against metrics, checkpoint checksums)."""
    from dadagger.storage.verify import verify

    problems = verify(run_dir)
    for problem in problems:
        typer.echo(f"problem: {problem}")
    if problems:
        raise typer.Exit(1)
    typer.echo(f"{run_dir}: consistent")


@app.command("sweep", cls=flags.ConfigCommand)
def sweep_cmd(
    sweep: Annotated[
        str | None,
        typer.Argument(
            help="A preset name (see --list) or a YAML/TOML sweep file.", show_default=False
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Sweep directory: sweep.yaml and runs/<name>/; rerun the same command to resume.",
            show_default=False,
        ),
    ] = None,
    backend: Annotated[
        str,
        flags.choice_option(
            "--backend",
            choices=_BACKENDS,
            help=(
                "local (a process pool here) or ray (tasks on a Ray cluster; nodes that do not "
                "see --out ship each commit back)."
            ),
        ),
    ] = "local",
    workers: Annotated[
        int | None,
        typer.Option(
            help="Runs at once (default: the CPU count; with ray, the cluster's CPUs).",
            show_default=False,
        ),
    ] = None,
    ray_address: Annotated[
        str | None,
        typer.Option(
            help=(
                "Ray cluster to join, e.g. auto or ray://HOST:10001 (default: start a local Ray "
                "with --workers CPUs)."
            ),
            show_default=False,
        ),
    ] = None,
    list_: Annotated[
        bool, typer.Option("--list", help="List the presets with their descriptions and exit.")
    ] = False,
    only: Annotated[
        str | None,
        typer.Option(
            help="Run only the runs whose name matches this glob, e.g. 'dadagger-M10-*-s0'.",
            show_default=False,
        ),
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print the run names and exit; runs nothing.")
    ] = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", help="No overall progress bar (run state lines stay).")
    ] = False,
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
        resolved = dataclasses.replace(
            resolved, runs=[r for r in resolved.runs if fnmatch.fnmatchcase(r[0], only)]
        )
        if not resolved.runs:
            raise UserError(f"--only {only!r}: no run of {sweep} matches (see --dry-run)")
    if dry_run:
        for name, _ in resolved.runs:
            typer.echo(name)
        return
    if out is None:
        raise UserError("--out DIR is required (the sweep directory)")
    outcome = sweeps.run_sweep(
        resolved, out, backend=backend, workers=workers, ray_address=ray_address, progress=not quiet
    )
    typer.echo(
        f"{out}: {len(outcome.finished)} runs finished now, {len(outcome.skipped)} earlier, "
        f"{len(outcome.failed)} failed"
        + (f" ({', '.join(outcome.failed)})" if outcome.failed else "")
    )
    if outcome.failed:
        raise typer.Exit(1)


@app.command("report", cls=flags.ConfigCommand)
def report_cmd(
    sweep_dir: Annotated[
        Path,
        typer.Argument(help="A sweep directory written by `dadagger sweep`.", show_default=False),
    ],
    expert_return: Annotated[
        float | None,
        typer.Option(
            help=(
                "Expert's return: a level line on the return plots and the '% of expert' column "
                "(default: report.expert_return in sweep.yaml)."
            ),
            show_default=False,
        ),
    ] = None,
    against: Annotated[
        Path | None,
        typer.Option(
            help=(
                "An earlier sweep's summary.csv: report.md gains a section comparing each "
                "configuration with it (final return, test success, labels) by the report's test."
            ),
            show_default=False,
        ),
    ] = None,
) -> None:
    """Write report.md, summary.csv and plots (return and success vs iteration and vs expert
    queries)."""
    from dadagger.experiments.report import write_report

    written = write_report(sweep_dir, expert_return=expert_return, against=against)
    typer.echo("wrote " + ", ".join(str(p) for p in written))


@app.command("screen", cls=flags.ConfigCommand)
@flags.config_options(
    ("alpha", "threshold", "rule_kwargs", "members", "expert"),
    panel="Config keys (each rule's; left out, the run's own)",
    default_text="the run's",
)
def screen_cmd(
    ctx: typer.Context,
    run_dirs: Annotated[
        list[Path],
        typer.Argument(
            help=(
                "Run directories of one configuration (its seeds) made with --record-rollouts, "
                "or a sweep directory of them."
            ),
            show_default=False,
        ),
    ],
    methods: Annotated[
        str,
        typer.Option(
            help=(
                "Comma-separated rules to screen: names from `dadagger methods` or user rule "
                "classes (package.module:attr, path/file.py:attr), as --method takes them "
                "(default: every built-in rule and the run's own; threshold only with a "
                "--threshold)."
            ),
        ),
    ] = "",
    random_draws: Annotated[
        int,
        typer.Option(
            metavar="INT",
            help="Draws of random querying beside its expectation (draw 0 is the run's stream).",
        ),
    ] = 5,
    out: Annotated[
        Path | None,
        typer.Option(
            metavar="DIR",
            help=(
                "Where screen.csv, screen_summary.csv, screen.md and screen.png go (default: "
                "RUN_DIR/screen for one run or sweep directory)."
            ),
            show_default=False,
        ),
    ] = None,
    **keys: Any,
) -> None:
    """Replay a run's recorded roll-outs and measure every rule's error capture on the same
    states: the share of the learner's action error its selection holds over the share of
    states it selects (random querying: 1 in expectation), asking the run's expert about every
    state (diagnostic answers, never learnt from)."""
    from dadagger.experiments.screen import screen
    from dadagger.experiments.screen_report import summary_table, write_screen

    if out is None:
        if len(run_dirs) != 1:
            raise UserError("--out DIR is required when screening several run directories")
        out = run_dirs[0] / "screen"
    chosen = [m.strip() for m in methods.split(",") if m.strip()] or None
    result = screen(
        run_dirs,
        methods=chosen,
        overrides=flags.given(ctx, keys),
        draws=random_draws,
        echo=typer.echo,
    )
    written = write_screen(result, out)
    typer.echo("\n".join(summary_table(result)))
    typer.echo("wrote " + ", ".join(str(p) for p in written))


@app.command("export", cls=flags.ConfigCommand)
def export_cmd(
    run_dir: Annotated[Path, typer.Argument(help="A run directory.", show_default=False)],
    format_: Annotated[
        str,
        flags.choice_option(
            "--format",
            choices=_EXPORT_FORMATS,
            help=(
                "parquet (the labelled states with their provenance) or minari (the recorded "
                "roll-out episodes with the expert's labels; needs record_rollouts)."
            ),
            show_default=False,
        ),
    ],
    out: Annotated[
        Path,
        typer.Option(
            help=(
                "parquet: the file to write; minari: the Minari root (MINARI_DATASETS_PATH) to "
                "add the dataset to."
            ),
            show_default=False,
        ),
    ],
    dataset_id: Annotated[
        str | None,
        typer.Option(
            help="minari: the dataset id (default: dadagger/<run-name>-v0).", show_default=False
        ),
    ] = None,
) -> None:
    """Export a run's committed data to Parquet (pandas, Hugging Face datasets) or Minari."""
    from dadagger.storage import export

    if format_ == "parquet":
        typer.echo(f"wrote {export.export_parquet(run_dir, out)}")
    else:
        dataset_id = export.export_minari(run_dir, out, dataset_id)
        typer.echo(
            f"wrote Minari dataset {dataset_id} in {out}; load it with MINARI_DATASETS_PATH={out} "
            f"and minari.load_dataset({dataset_id!r})"
        )


def main(argv: list[str] | None = None) -> None:
    """The ``dadagger`` command: a bad input is one ``error:`` line and exit code 2, never a
    traceback (typer's own usage errors included)."""
    try:
        code = app(args=argv, standalone_mode=False, prog_name="dadagger")
    except UserError as exc:
        _fail(str(exc))
    except typer.TyperException as exc:  # the usage errors of typer's click: bad flag or value
        if type(exc).__name__ == "NoArgsIsHelpError":
            typer.echo(exc.ctx.get_help())  # type: ignore[attr-defined]
            sys.exit(0)
        _fail(exc.format_message(), getattr(exc, "exit_code", 2))
    except (KeyboardInterrupt, typer.Abort):
        _fail("interrupted (a run resumes from its last committed iteration with --resume)", 130)
    sys.exit(code if isinstance(code, int) else 0)


def _fail(message: str, code: int = 2) -> None:
    typer.echo(f"error: {' '.join(message.split())}", err=True)  # one line, whatever the message
    sys.exit(code)


if __name__ == "__main__":
    main()
