"""Command-line flags generated from RunConfig's fields: every config key is a typed ``--flag``
with its choices, help and default, so a key added to the config is a flag with no CLI change.

A list or mapping key takes a natural form or JSON: ``--hidden 64 64``, ``--hidden 64,64`` or
``--hidden [64,64]``; ``--env-kwargs lap_complete_percent=0.95 continuous=false`` (each VALUE read
as JSON, else as text) or ``--env-kwargs '{"lap_complete_percent": 0.95}'``; an optional key takes
``none``. Every command that takes a config key (``run``, ``expert eval``) gets its flag from here
(``config_options``), and a command's other choice-valued options are checked the same way
(``choice_option``).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import shlex
from collections.abc import Callable, Iterable
from typing import Annotated, Any, Literal, get_args, get_origin, get_type_hints

import typer
from typer.core import TyperCommand

from dadagger.config import KEYS, RunConfig, hint_alternatives

_BY_NAME = {f.name: f for f in dataclasses.fields(RunConfig)}
FIELDS = {name: _BY_NAME[name] for name in KEYS}  # in the order of --help and config-keys
HINTS = get_type_hints(RunConfig)
_MANY = "\x00many:"  # marks the tokens of ``--hidden 64 64`` gathered by ConfigCommand


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def default_of(name: str) -> Any:
    f = FIELDS[name]
    if f.default is not dataclasses.MISSING:
        return f.default
    assert f.default_factory is not dataclasses.MISSING  # every RunConfig key has a default
    return f.default_factory()


def help_of(name: str) -> str:
    return f"{FIELDS[name].metadata['help']} (default: {json.dumps(default_of(name))})"


def config_parameters(
    panel: str,
    taken: set[str],
    names: Iterable[str] | None = None,
    default_text: str | None = None,
) -> list[inspect.Parameter]:
    """One keyword parameter per config key (``names``: these keys only), annotated for typer
    (``taken``: names the command already uses for its own options; a config key may not
    shadow one; ``default_text``: what the help calls the default, in place of the config's,
    for a command whose keys default to something else, such as a saved run's values)."""
    params = []
    for name in FIELDS if names is None else names:
        if name in taken:
            raise RuntimeError(f"config key {name!r} clashes with an option of the command")
        hint = HINTS[name]
        if hint is bool:
            option = typer.Option(
                f"{flag(name)}/--no-{name.replace('_', '-')}",
                help=_help(name, default_text),
                rich_help_panel=panel,
                show_default=False,
            )
            annotation: Any = Annotated[bool, option]
        else:
            option = typer.Option(
                flag(name),
                help=_help(name, default_text),
                parser=parser_for(name, hint),
                metavar=metavar_for(hint),
                rich_help_panel=panel,
                show_default=False,
            )
            annotation = Annotated[Any, option]
        params.append(
            inspect.Parameter(
                name,
                inspect.Parameter.KEYWORD_ONLY,
                annotation=annotation,
                default=default_of(name),
            )
        )
    return params


def config_options(
    names: Iterable[str] | None = None,
    *,
    panel: str | None = None,
    default_text: str | None = None,
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """A command's decorator (under ``app.command(cls=ConfigCommand)``): the config keys
    ``names`` (all if None) become its flags, each declared once, here, from RunConfig's field
    (type, choices, help, default), and reach the command in its ``**keys`` (``default_text``:
    see :func:`config_parameters`; such a command tells a key given from one left out with
    :func:`given`)."""

    def decorate(command: Callable[..., Any]) -> Callable[..., Any]:
        own = [
            p
            for p in inspect.signature(command, eval_str=True).parameters.values()
            if p.kind is not inspect.Parameter.VAR_KEYWORD
        ]
        keys = config_parameters(panel or "Options", {p.name for p in own}, names, default_text)
        signature = inspect.Signature([*own, *keys])
        command.__signature__ = signature  # type: ignore[attr-defined]
        command.__annotations__ = {p.name: p.annotation for p in signature.parameters.values()}
        return command

    return decorate


def choice_option(*decls: str, choices: Iterable[str], **kwargs: Any) -> Any:
    """A ``typer.Option`` whose value must be one of ``choices``, checked as a config key's
    choices are: shown as ``{a,b}``, and a bad value is one line (``Invalid value for
    '--format': 'x' is not one of parquet, minari``)."""
    hint = Literal[tuple(choices)]  # type: ignore[valid-type]
    return typer.Option(*decls, parser=parser_for(decls[0], hint), metavar=_metavar(hint), **kwargs)


def _help(name: str, default_text: str | None = None) -> str:
    if default_text is not None:
        return f"{FIELDS[name].metadata['help']}  [default: {default_text}]"
    default = default_of(name)
    shown = (
        "none"
        if default is None
        else default
        if isinstance(default, (str, bool))
        else json.dumps(default)
    )
    return f"{FIELDS[name].metadata['help']}  [default: {shown}]"


def given(ctx: typer.Context, values: dict[str, Any]) -> dict[str, Any]:
    """The config keys set on the command line (not left at their defaults)."""
    return {
        name: value
        for name, value in values.items()
        if name in FIELDS
        and getattr(ctx.get_parameter_source(name), "name", "DEFAULT")
        not in ("DEFAULT", "DEFAULT_MAP")
    }


_METAVARS = {"int": "INT", "float": "FLOAT", "str": "TEXT", "Path": "PATH"}  # typer's type names


class ConfigCommand(TyperCommand):
    """Gathers the values after one of its list or mapping flags (``--hidden 64 64``) into one
    token, and prints its help as argparse and tyro do (a table of 40 flags does not fit a
    terminal)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rich_markup_mode = None
        for param in self.params:  # one style of metavar: the config keys' (INT, not <int>)
            if param.param_type_name == "argument":
                param.metavar = str(param.name).upper()
            elif param.metavar is None:
                bare = param.bare_type()  # type: ignore[attr-defined]
                param.metavar = _METAVARS.get(bare.removeprefix("list[").rstrip("]"))

    def format_options(self, ctx: Any, formatter: Any) -> None:
        sections: dict[str, list[tuple[str, str]]] = {}
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is None:
                continue
            if param.param_type_name == "argument":
                sections.setdefault("Arguments", []).append((str(param.metavar), record[1]))
            else:
                panel = getattr(param, "rich_help_panel", None) or "Options"
                sections.setdefault(panel, []).append(record)
        for panel, rows in sections.items():
            with formatter.section(panel):
                formatter.write_dl(rows)

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        many = {flag(p.name) for p in self.params if p.name in FIELDS and _container(HINTS[p.name])}
        return super().parse_args(ctx, gather_many(args, many))


def gather_many(args: list[str], many: set[str]) -> list[str]:
    """``args`` with the values after each flag in ``many`` (up to the next ``-`` token) as one
    token when there are two or more."""
    out, i = [], 0
    while i < len(args):
        out.append(args[i])
        if args[i] in many:
            j = i + 1
            while j < len(args) and not args[j].startswith("-"):
                j += 1
            if j - i > 2:  # two or more values: hand them over as one token
                out.append(_MANY + json.dumps(args[i + 1 : j]))
                i = j
                continue
        i += 1
    return out


def retired_set(items: list[str]) -> str:
    """The error for the retired ``--set KEY=VALUE``: it names the flags that replace it."""
    flags = [_as_flag(item) for item in items]
    if all(flags):
        return f"--set is retired: give {' '.join(map(str, flags))} instead (dadagger run --help)"
    return (
        "--set is retired: give each config key as its own flag, e.g. --epochs 3 instead of "
        "--set epochs=3 (dadagger run --help lists them)"
    )


def _as_flag(item: str) -> str | None:
    """``--set`` ``item`` as its key's flag, or None if ``item`` names no key."""
    key, sep, raw = item.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or key not in FIELDS:
        return None
    if HINTS[key] is bool:
        on = raw.strip().lower() in ("true", "1", "yes")
        return flag(key) if on else f"--no-{key.replace('_', '-')}"
    value = _json_or_text(raw)
    if isinstance(value, list) and value and all(isinstance(v, (int, float, str)) for v in value):
        return " ".join([flag(key), *(shlex.quote(str(v)) for v in value)])
    return f"{flag(key)} {shlex.quote(value if isinstance(value, str) else raw)}"


def parser_for(name: str, hint: Any) -> Callable[[Any], Any]:
    def parse(value: Any) -> Any:
        if not isinstance(value, str):  # a default, already typed
            return value
        try:
            return _parse_text(value, hint)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None

    parse.__name__ = f"parse_{name}"
    return parse


def metavar_for(hint: Any) -> str:
    options = hint_alternatives(hint)
    words = [_metavar(o) for o in options if o is not type(None)]
    return "|".join(words) + ("|none" if type(None) in options else "")


def _metavar(hint: Any) -> str:
    if get_origin(hint) is Literal:
        return "{" + ",".join(map(str, get_args(hint))) + "}"
    if hint is list or get_origin(hint) is list:
        item = (get_args(hint) or (str,))[0]
        return f"{_metavar(item)} ..."
    if hint is dict or get_origin(hint) is dict:
        return "KEY=VALUE ..."
    return {int: "INT", float: "FLOAT", str: "TEXT"}.get(hint, "JSON")


def _container(hint: Any) -> bool:
    return any(o in (list, dict) or get_origin(o) in (list, dict) for o in hint_alternatives(hint))


def _parse_text(text: str, hint: Any) -> Any:
    """``text`` as a value of ``hint``; ValueError says what was expected."""
    parts = json.loads(text[len(_MANY) :]) if text.startswith(_MANY) else None
    options = hint_alternatives(hint)
    if parts is None and type(None) in options and text.strip().lower() in ("none", "null"):
        return None
    kinds = [o for o in options if o is not type(None)]
    scalars = [k for k in kinds if not _container(k)]
    if parts is None and len(kinds) > 1 and scalars:  # e.g. auto, of list[int] | "auto"
        problems = []
        for kind in scalars:
            try:
                return _scalar(text, kind)
            except ValueError as exc:
                problems.append(str(exc))
        if len(scalars) == len(kinds):
            raise ValueError("; ".join(problems))
    kind = kinds[0]
    if kind is list or get_origin(kind) is list:
        return _parse_list(text, parts, (get_args(kind) or (Any,))[0])
    if kind is dict or get_origin(kind) is dict:
        return _parse_dict(text, parts)
    if parts is not None:
        raise ValueError(f"takes one value, got {len(parts)}: {' '.join(parts)}")
    return _scalar(text, kind)


def _scalar(text: str, kind: Any) -> Any:
    if get_origin(kind) is Literal:
        choices = get_args(kind)
        if text not in choices:
            raise ValueError(f"{text!r} is not one of {', '.join(map(str, choices))}")
        return text
    if kind is bool:
        lowered = text.strip().lower()
        if lowered not in ("true", "false", "1", "0", "yes", "no"):
            raise ValueError(f"{text!r} is not true or false")
        return lowered in ("true", "1", "yes")
    if kind is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError(f"{text!r} is not an integer") from None
    if kind is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"{text!r} is not a number") from None
    if kind in (str, Any):
        return text
    return _json_or_text(text)


def _parse_list(text: str, parts: list[str] | None, item: Any) -> list:
    if parts is None:
        stripped = text.strip()
        if stripped.startswith("["):
            try:
                value = json.loads(stripped)
            except ValueError as exc:
                raise ValueError(f"not a JSON list ({exc})") from None
            return value  # RunConfig checks the items' types
        parts = stripped.replace(",", " ").split()
    return [_scalar(p, item) if item is not Any else _json_or_text(p) for p in parts]


def _parse_dict(text: str, parts: list[str] | None) -> dict:
    if parts is None:
        stripped = text.strip()
        if stripped.startswith("{"):
            try:
                value = json.loads(stripped)
            except ValueError as exc:
                raise ValueError(f"not a JSON object ({exc})") from None
            if not isinstance(value, dict):
                raise ValueError("expected a JSON object")
            return value
        parts = [stripped] if stripped else []
    out = {}
    for part in parts:
        key, sep, raw = part.partition("=")
        if not sep or not key:
            raise ValueError(f"{part!r}: expected KEY=VALUE or a JSON object")
        out[key] = _json_or_text(raw)
    return out


def _json_or_text(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text
