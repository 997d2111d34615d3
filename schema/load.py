"""`load(cls, data, source)`: one mapping of a file, validated against a (nested) dataclass.

Unknown keys, missing required keys (fields without a default), types, bounds, choices and
enums, each error a `ConfigError` naming the file, the dotted key and the value. A field's
type says how its value is read:

    float            a finite number (not a bool)          int    a whole number
    bool             true or false                         str    a non-empty string
    Path             a path (a non-empty string)           Enum   one of its values
    tuple[str, ...]  a list of strings (one string: a list of one; null: none)
    tuple[float, …]  a list of that many finite numbers    X | None   null, or an X
    a dataclass      a mapping of its own keys (null or empty: all defaults), keys prefixed `name.`

A field's `param` adds bounds, choices and `check`/`parse` hooks (schema.fields).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import os
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from schema.errors import ConfigError, check_keys
from schema.fields import Invalid, Param, choices_text, hints, spec, without_none


def load(cls: type, data: Any, source: str, prefix: str = "",
         readers: Mapping[str, Callable[[Any, str], Any]] | None = None) -> Any:
    """An instance of dataclass `cls` from the mapping `data` of file `source`; keys under
    `prefix` in messages (e.g. "mocap."). `readers` read the named keys' values themselves,
    as `reader(value, source)` (a union of sections, another module's format)."""
    readers = readers or {}
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix.rstrip(".") or "<top level>", data, "must be a mapping")
    keyed = [f for f in dataclasses.fields(cls) if f.init and spec(f).from_file]
    required = [f.name for f in keyed if f.default is dataclasses.MISSING
                and f.default_factory is dataclasses.MISSING]
    check_keys(data, [f.name for f in keyed], required, source, prefix)
    types = hints(cls)
    values = {}
    for f in keyed:
        if f.name in readers:
            values[f.name] = readers[f.name](data.get(f.name), source)
        elif f.name in data:
            values[f.name] = _field(types[f.name], spec(f), data[f.name], source, prefix + f.name)
    return cls(**values)


def _field(tp: Any, p: Param, raw: Any, source: str, key: str) -> Any:
    inner, optional = without_none(tp)
    if dataclasses.is_dataclass(inner):
        return load(inner, raw or {}, source, key + ".")
    try:
        if optional and raw is None:
            return None
        value = p.parse(raw) if p.parse is not None else _typed(inner, p, raw)
        if p.choices is not None and value not in p.choices:
            raise Invalid(f"must be {choices_text(p.choices)}")
        reason = p.file_reason(value) if p.bounded() else None
        if reason is not None:
            raise Invalid(reason, value)
        if p.check is not None:
            p.check(value)
    except Invalid as exc:
        raise ConfigError(source, key, raw if exc.shown is dataclasses.MISSING else exc.shown,
                          exc.reason) from None
    return value


def _typed(tp: Any, p: Param, raw: Any) -> Any:
    """`raw` read as type `tp` (Invalid with the type's wording otherwise)."""
    if tp is bool:
        if not isinstance(raw, bool):
            raise Invalid("must be true or false")
        return raw
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise Invalid("must be a whole number" + ("" if p.low is None else f" >= {p.low}"))
        if p.below(raw) or p.above(raw):
            raise Invalid(f"must be a whole number in {p.interval()}" if p.high is not None
                          else f"must be a whole number >= {p.low}")
        return raw
    if tp is float:
        if not _finite(raw):
            raise Invalid("must be a finite number")
        return float(raw)
    if tp is str:
        if not isinstance(raw, str) or (not p.allow_empty and not raw.strip()):
            raise Invalid("must be a string" if p.allow_empty else "must be a non-empty string")
        return raw
    if tp is Path:
        if isinstance(raw, os.PathLike):
            raw = os.fspath(raw)
        if not isinstance(raw, str) or not raw.strip():
            raise Invalid("must be a path (a non-empty string)")
        return Path(raw).expanduser()
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        if not isinstance(raw, str) and all(isinstance(m.value, str) for m in tp):
            raise Invalid("must be a non-empty string")
        for member in tp:
            if raw == member.value:
                return member
        raise Invalid(f"must be {choices_text(tuple(m.value for m in tp))}")
    if typing.get_origin(tp) is tuple:
        return _tuple(typing.get_args(tp), raw)
    raise TypeError(f"schema.load cannot read a field of type {tp!r}")


def _tuple(args: tuple[Any, ...], raw: Any) -> tuple:
    if len(args) == 2 and args[1] is Ellipsis and args[0] is str:
        value = () if raw is None else [raw] if isinstance(raw, str) else raw
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise Invalid("must be a list of strings")
        return tuple(value)
    if all(a is float for a in args):
        if not isinstance(raw, list | tuple) or len(raw) != len(args) or not all(_finite(v) for v in raw):
            raise Invalid(f"must be a list of {len(args)} finite numbers")
        return tuple(float(v) for v in raw)
    raise TypeError(f"schema.load cannot read a tuple of {args!r}")


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
