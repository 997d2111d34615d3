"""Command-line options generated from a dataclass's fields, and the command that repeats them.

    add_arguments(parser, RunOptions)           # one option per field
    RunOptions(**values(parser.parse_args()))   # back to the dataclass
    command_args(options)                       # ["--steps", "2000", ...], in field order

A field `name` is the option `--name-with-dashes`; a `param(flag=...)` name is kept beside
it as an alias (and is the one written into recorded commands). The type says the kind of
option: bool → a switch, `bool | None` → `--x` / `--no-x`, int and float → typed values,
`tuple[float, float]` → two values, `param(choices=...)` → choices. `param(cli={...})`
adds argparse keywords (metavar, nargs, const, choices) and three of its own: positional
(the argument has no dashes), record (False: never written into a command) and no_help
(the help of `--no-x`). `cli=False` leaves a field off the command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from collections.abc import Iterable, Mapping
from typing import Any

from schema.fields import Param, hints, spec, without_none

OWN_KEYS = ("positional", "record", "no_help")
"""`param(cli=...)` keys read here, not passed to argparse."""


def option_fields(cls: type, names: Iterable[str] | None = None) -> list[dataclasses.Field]:
    """The fields of `cls` that are command-line options (all, or those named, in field order)."""
    wanted = None if names is None else set(names)
    return [f for f in dataclasses.fields(cls) if spec(f).cli is not False
            and (wanted is None or f.name in wanted)]


def flags(f: dataclasses.Field) -> list[str]:
    """The option strings of a field: its own `--flag` (if any), then `--field-name`."""
    p = spec(f)
    own = [] if p.flag is None else [f"--{p.flag}"]
    canonical = f"--{f.name.replace('_', '-')}"
    return own + ([canonical] if canonical not in own else [])


def add_arguments(parser: argparse.ArgumentParser, cls: type, names: Iterable[str] | None = None, *,
                  suffix: Mapping[str, str] | None = None, dest: Mapping[str, str] | None = None) -> None:
    """One option per field of `cls` (or of the fields named); `suffix` is appended to a field's
    help, `dest` renames a field's attribute in the parsed namespace."""
    suffix, dest = suffix or {}, dest or {}
    types = hints(cls)
    for f in option_fields(cls, names):
        p = spec(f)
        cli = dict(p.cli or {})
        own = {k: cli.pop(k) for k in OWN_KEYS if k in cli}
        tp, optional = without_none(types[f.name])
        text = (p.doc + suffix.get(f.name, "")).replace("%", "%%")
        default = None if f.default is dataclasses.MISSING else f.default
        kw: dict[str, Any] = dict(help=text)
        if p.choices is not None:
            kw["choices"] = list(p.choices)
        if tp is bool and optional:
            group = parser.add_mutually_exclusive_group()
            target = dest.get(f.name, f.name)
            group.add_argument(*flags(f), dest=target, action="store_true", default=default, **kw, **cli)
            group.add_argument(f"--no-{f.name.replace('_', '-')}", dest=target, action="store_false",
                               help=own.get("no_help", "").replace("%", "%%"))
            continue
        if tp is bool:
            kw["action"] = "store_true"
        elif typing.get_origin(tp) is tuple:
            args = typing.get_args(tp)
            kw.update(nargs=len(args), type=args[0])
        elif tp in (int, float):
            kw["type"] = tp
        kw["default"] = default
        kw.update(cli)
        if own.get("positional"):
            kw.pop("default")
            parser.add_argument(dest.get(f.name, f.name), **kw)
        else:
            parser.add_argument(*flags(f), dest=dest.get(f.name, f.name), **kw)


def values(args: argparse.Namespace, cls: type, names: Iterable[str] | None = None) -> dict[str, Any]:
    """The parsed value of every option field of `cls` (or of those named), by field name
    (several values as the field's tuple)."""
    got = {f.name: getattr(args, f.name) for f in option_fields(cls, names)}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in got.items()}


def command_args(instance: Any) -> list[str]:
    """The arguments that give `instance` again, in field order: positionals first, then each
    option whose value is not its default (a `pinned` one always), with the field's own flag."""
    positional, options = [], []
    for f in option_fields(type(instance)):
        p, value = spec(f), getattr(instance, f.name)
        cli = p.cli or {}
        if cli.get("positional"):
            positional.append(str(value))
        elif cli.get("record", True) and (p.pinned or (value is not None and value != f.default)):
            options += _written(flags(f)[0], p, value)
    return positional + options


def _written(flag: str, p: Param, value: Any) -> list[str]:
    if value is True or ("const" in (p.cli or {}) and value == p.cli["const"]):
        return [flag]
    if isinstance(value, list | tuple):
        return [flag, *(str(v) for v in value)]
    return [flag, str(value)]
