"""Command-line flags generated from RunConfig's fields: every config key is a typed ``--flag``
with its choices, help and default, so a key added to the config is a flag with no CLI change.

A list or mapping key takes JSON or a natural form: ``--hidden 64 64``, ``--hidden 64,64``,
``--env-kwargs lap_complete_percent=0.95 continuous=false``; an optional key takes ``none``.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
from collections.abc import Callable
from typing import Annotated, Any, Literal, get_args, get_origin, get_type_hints

import typer
from typer.core import TyperCommand

from dadagger.config import RunConfig, hint_alternatives
from dadagger.errors import UserError

FIELDS = {f.name: f for f in dataclasses.fields(RunConfig)}
HINTS = get_type_hints(RunConfig)
_MANY = "\x00many:"  # marks the tokens of ``--hidden 64 64`` gathered by RunCommand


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


def config_parameters(panel: str, taken: set[str]) -> list[inspect.Parameter]:
    """One keyword parameter per config key, annotated for typer (``taken``: names the
    command already uses for its own options; a config key may not shadow one)."""
    params = []
    for name in FIELDS:
        if name in taken:
            raise RuntimeError(f"config key {name!r} clashes with an option of `dadagger run`")
        hint = HINTS[name]
        if hint is bool:
            option = typer.Option(
                f"{flag(name)}/--no-{name.replace('_', '-')}",
                help=_help(name),
                rich_help_panel=panel,
                show_default=False,
            )
            annotation: Any = Annotated[bool, option]
        else:
            option = typer.Option(
                flag(name),
                help=_help(name),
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


def _help(name: str) -> str:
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


class RunCommand(TyperCommand):
    """Gathers the values after a list or mapping flag (``--hidden 64 64``) into one token, and
    prints its help as argparse and tyro do (a table of 40 flags does not fit a terminal)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rich_markup_mode = None

    def format_options(self, ctx: Any, formatter: Any) -> None:
        sections: dict[str, list[tuple[str, str]]] = {}
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is not None:
                panel = getattr(param, "rich_help_panel", None) or "Options"
                sections.setdefault(panel, []).append(record)
        for panel, rows in sections.items():
            with formatter.section(panel):
                formatter.write_dl(rows)

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        return super().parse_args(ctx, gather_many(args))


def gather_many(args: list[str]) -> list[str]:
    many = {flag(n) for n in FIELDS if _container(HINTS[n])}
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


def parse_sets(items: list[str]) -> dict[str, Any]:
    """The old ``--set KEY=VALUE`` form: VALUE read as the key's flag reads it (JSON also)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep:
            raise UserError(
                f"--set {item!r}: expected KEY=VALUE (or use the key's own flag, e.g. --epochs 3)"
            )
        if key not in FIELDS:
            raise UserError(f"--set {item!r}: unknown key(s) {key} (keys: `dadagger config-keys`)")
        try:
            out[key] = _parse_text(raw, HINTS[key], legacy=True)
        except ValueError as exc:
            raise UserError(f"--set {key}: {exc} (the same as {flag(key)})") from None
    return out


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


def _parse_text(text: str, hint: Any, legacy: bool = False) -> Any:
    """``text`` as a value of ``hint``; ValueError says what was expected."""
    parts = json.loads(text[len(_MANY) :]) if text.startswith(_MANY) else None
    options = hint_alternatives(hint)
    if parts is None and type(None) in options and text.strip().lower() in ("none", "null"):
        return None
    kind = next(o for o in options if o is not type(None))
    if kind is list or get_origin(kind) is list:
        return _parse_list(text, parts, (get_args(kind) or (Any,))[0])
    if kind is dict or get_origin(kind) is dict:
        return _parse_dict(text, parts)
    if parts is not None:
        raise ValueError(f"takes one value, got {len(parts)}: {' '.join(parts)}")
    if legacy and len(text) >= 2 and text[0] == text[-1] == '"':
        text = json.loads(text)  # --set act="sample": the old JSON-quoted string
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
