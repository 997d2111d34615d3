"""`to_plain(value)`: JSON-ready data of configurations, results and log sidecars.

One rule for every writer: an enum is written as its value (the form each reader parses
back: `Task("hover")`, `FailsafeAction("descend")`; the supervisor's modes have their
names as values), a dataclass as the mapping of its fields, a path as its text, a tuple,
list or set as a list, a numpy array or scalar as numbers (through `tolist`, without
importing numpy). Anything else is left as it is, so `json.dumps` still refuses what has
no JSON form (TypeError).
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any


def to_plain(value: Any) -> Any:
    """`value` with every part turned into JSON data by the rule above."""
    if value is None or isinstance(value, str | bool | int | float):
        return value
    if isinstance(value, enum.Enum):
        return to_plain(value.value)
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, Mapping):
        return {k: to_plain(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, list | tuple | set | frozenset):
        return [to_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return to_plain(value.tolist())
    return value
