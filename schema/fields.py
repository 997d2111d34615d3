"""`param`: a dataclass field with its bounds, unit, doc and choices, and the checks they imply.

The bound is one description with two wordings: a file's (`file_reason`: "must be positive",
"must be in [5.0, 1000.0]", as `ConfigError` shows it) and an option's (`option_reason`:
"steps must be positive, got -5", "learning_rate must be > 0, got 0.0": whole numbers read as
counts, quantities as inequalities).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import operator
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass
from typing import Any

KEY = "schema"
"""The key of a field's metadata that holds its `Param`."""

POSITIVE = {"low": 0, "low_open": True}
"""`param(..., **POSITIVE)`: above zero."""
NON_NEGATIVE = {"low": 0}
"""`param(..., **NON_NEGATIVE)`: zero or above."""


class Invalid(ValueError):
    """A `check` or `parse` hook refuses a value; `shown` is the value the message names
    (default: the value as written)."""

    def __init__(self, reason: str, shown: Any = MISSING):
        super().__init__(reason)
        self.reason, self.shown = reason, shown


@dataclass(frozen=True)
class Param:
    """What a field accepts and what it means, beside its type and default."""

    low: float | None = None
    """Lowest value (None: unbounded)."""
    high: float | None = None
    """Highest value (None: unbounded)."""
    low_open: bool = False
    """The value must lie above `low`, not at it."""
    high_open: bool = False
    """The value must lie below `high`, not at it."""
    unit: str = ""
    """The unit, for help texts ("s", "m", "1/s")."""
    doc: str = ""
    """One line: what the value means (the help of its command-line option)."""
    choices: tuple[Any, ...] | None = None
    """The values allowed, where they are few."""
    allow_empty: bool = False
    """A string may be empty."""
    check: Callable[[Any], None] | None = None
    """Further rule on the typed value; raises `Invalid(reason)`."""
    parse: Callable[[Any], Any] | None = None
    """Replaces the type-driven reading of a file's value; raises `Invalid(reason)`."""
    from_file: bool = True
    """False: not a key of the file (set by the program, e.g. the file's name)."""
    flag: str | None = None
    """An older option name (without dashes), kept beside --field-name and written into
    recorded commands (schema.cli)."""
    cli: Mapping[str, Any] | bool | None = None
    """Extra argparse keywords (metavar, nargs, const, …); `False` leaves the field off the command line."""
    pinned: bool = False
    """Always written into a recorded command line, even at its default."""

    def bounded(self) -> bool:
        return self.low is not None or self.high is not None

    def interval(self) -> str:
        low = "-inf" if self.low is None else self.low
        high = "inf" if self.high is None else self.high
        return f"{'(' if self.low_open else '['}{low}, {high}{')' if self.high_open else ']'}"

    def below(self, value: float) -> bool:
        return self.low is not None and (value < self.low or (self.low_open and value == self.low))

    def above(self, value: float) -> bool:
        return self.high is not None and (value > self.high or (self.high_open and value == self.high))

    def file_reason(self, value: float) -> str | None:
        """Why a file's number breaks the bound, in words; None if it keeps it."""
        if not (isinstance(value, int | float) and not math.isnan(value)):
            return None
        if self.below(value):
            if self.low == 0:
                return "must be positive" if self.low_open else "must not be negative"
            if self.high is None:
                return f"must be {'above' if self.low_open else 'at least'} {self.low}"
            return f"must be in {self.interval()}"
        if self.above(value):
            if self.low is None or self.low == 0:
                return f"must be {'below' if self.high_open else 'at most'} {self.high}"
            return f"must be in {self.interval()}"
        return None

    def option_reason(self, value: Any, whole: bool) -> str | None:
        """Why an option's value breaks the bound, as `must be …` (counts in words,
        quantities as inequalities, two-sided bounds as an interval with the unit)."""
        if not (isinstance(value, int | float) and not isinstance(value, bool)):
            return None
        if not (self.below(value) or self.above(value) or math.isnan(value)):
            return None
        if self.low is not None and self.high is not None:
            return f"must be in {self.interval()}" + (f" {self.unit}" if self.unit else "")
        if self.low is not None:
            if whole:
                return "must be positive" if self.low_open and self.low == 0 else \
                    f"must be at least {self.low + 1 if self.low_open else self.low}"
            return f"must be {'>' if self.low_open else '>='} {self.low}"
        return f"must be {'<' if self.high_open else '<='} {self.high}"


def param(default: Any = MISSING, *, default_factory: Callable[[], Any] | Any = MISSING,
          low: float | None = None, high: float | None = None, low_open: bool = False,
          high_open: bool = False,
          unit: str = "", doc: str = "", choices: tuple[Any, ...] | None = None, allow_empty: bool = False,
          check: Callable[[Any], None] | None = None, parse: Callable[[Any], Any] | None = None,
          from_file: bool = True, flag: str | None = None, cli: Mapping[str, Any] | bool | None = None,
          pinned: bool = False) -> Any:
    """A dataclass field with a default (or none: required) and what it accepts (`Param`)."""
    meta = {KEY: Param(low, high, low_open, high_open, unit, doc, None if choices is None else tuple(choices),
                       allow_empty, check, parse, from_file, flag, cli, pinned)}
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


NO_PARAM = Param()


def spec(f: dataclasses.Field) -> Param:
    """A field's `Param` (an unbounded one for a plain field)."""
    return f.metadata.get(KEY, NO_PARAM)


def choices_text(choices: tuple[Any, ...]) -> str:
    """'a' or 'b'; 'a', 'b' or 'c'."""
    quoted = [repr(c) for c in choices]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


@functools.cache
def hints(cls: type) -> dict[str, Any]:
    """The resolved type of every field of a dataclass."""
    return typing.get_type_hints(cls)


def without_none(tp: Any) -> tuple[Any, bool]:
    """(the type, whether None is allowed) of `X | None`; other types unchanged."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        return (args[0] if len(args) == 1 else functools.reduce(operator.or_, args)), optional
    return tp, False


def check_fields(instance: Any) -> None:
    """Check an options object built in Python against its fields' bounds and choices:
    ValueError `NAME must be …, got VALUE` (None is "not given" and passes)."""
    types_ = hints(type(instance))
    for f in dataclasses.fields(instance):
        p, value = spec(f), getattr(instance, f.name)
        if value is None:
            continue
        if p.choices is not None and value not in p.choices:
            raise ValueError(f"{f.name} {value!r}: must be one of {', '.join(map(str, p.choices))}")
        if p.bounded():
            reason = p.option_reason(value, whole=without_none(types_[f.name])[0] is int)
            if reason is not None:
                raise ValueError(f"{f.name} {reason}, got {value!r}")
        if p.check is not None:
            try:
                p.check(value)
            except Invalid as exc:
                raise ValueError(f"{f.name} = {value!r}: {exc.reason}") from None
