"""The development scripts (scripts/) start, stay out of the installed package, and print their
figures one way; every command the docs and results READMEs show names options that exist."""

import ast
import importlib.util
import re
import shlex
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest
import typer

from dadagger.interfaces.cli import app
from scripts.output import print_results

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ("bench", "bench_car_racing", "soak", "train_sac")
DOCS = sorted(
    [
        ROOT / "README.md",
        ROOT / "CONTRIBUTING.md",
        *ROOT.glob("docs/*.md"),
        *ROOT.glob("results/**/*.md"),
    ]
)


@cache
def script_help(name: str) -> str:
    done = subprocess.run(
        [sys.executable, "-m", f"scripts.{name}", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.parametrize("name", SCRIPTS)
def test_each_script_starts_from_the_root(name):
    assert "usage:" in script_help(name)


def test_the_package_holds_no_development_script_and_no_upward_import():
    for old in ("dadagger.bench", "dadagger.soak", "dadagger.experts.train_sac"):
        assert importlib.util.find_spec(old) is None, old
    assert importlib.util.find_spec("dadagger.envs.car_racing.bench") is None
    src = ROOT / "src" / "dadagger"
    for path in src.rglob("*.py"):
        imported = {
            node.module or ""
            for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.ImportFrom)
        } | {
            alias.name
            for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Import)
            for alias in node.names
        }
        assert not any(m == "scripts" or m.startswith("scripts.") for m in imported), path
        if path.is_relative_to(src / "envs"):  # environments sit below the experts
            assert not any(m.startswith("dadagger.experts") for m in imported), path


def test_the_benchmarks_print_one_way(capsys):
    print_results({"a_seconds": 0.123456, "machine": "x86_64", "n": 3}, as_json=False)
    assert capsys.readouterr().out == "a_seconds 0.1235\nmachine   x86_64\nn         3\n"
    print_results({"a": 1.5}, as_json=True)
    assert capsys.readouterr().out == '{\n  "a": 1.5\n}\n'


def documented_commands() -> list[tuple[str, list[str]]]:
    """(where, words) of each `dadagger ...` and `python -m scripts.NAME ...` the docs show:
    code-block lines and inline code, continuation lines joined, shell operators split."""
    found = []
    for doc in DOCS:
        text = re.sub(r"\\\n\s*", " ", doc.read_text())
        chunks = re.findall(r"`([^`\n]+)`", text) + [
            line.strip() for line in text.splitlines() if line.startswith("    ")
        ]
        for chunk in chunks:
            for part in re.split(r"&&|\|\||;|\|", chunk):
                try:
                    words = shlex.split(part, comments=True)
                except ValueError:
                    continue
                if words[:1] == ["nohup"]:
                    words = words[1:]
                cut = [i for i, w in enumerate(words) if w in (">", "&") or w.startswith(">")]
                words = words[: cut[0]] if cut else words
                if words[:1] in (["dadagger"], [".venv/bin/dadagger"]) or (
                    words[:2] == ["python", "-m"] and words[2:3] and words[2].startswith("scripts.")
                ):
                    found.append((doc.relative_to(ROOT).as_posix(), words))
    return found


def test_every_documented_command_names_options_that_exist():
    commands = documented_commands()
    assert len(commands) > 50
    group = typer.main.get_command(app)
    for where, words in commands:
        if words[0] == "python":
            name = words[2].removeprefix("scripts.")
            assert name in SCRIPTS, (where, words)
            known = set(re.findall(r"--[a-z][a-z-]*", script_help(name)))
            rest = words[3:]
        else:
            cmd, rest = group, words[1:]
            while isinstance(cmd, typer.core.TyperGroup) and rest and rest[0] in cmd.commands:
                cmd, rest = cmd.commands[rest[0]], rest[1:]
            if isinstance(cmd, typer.core.TyperGroup):  # `dadagger ...`: no command named
                assert not rest or rest[0] == "...", (where, words)
                continue
            known = {"--help"} | {o for p in cmd.params for o in [*p.opts, *p.secondary_opts]}
        for word in rest:
            if word.startswith("--"):
                assert word.split("=")[0] in known, (where, " ".join(words))
