"""One error type for bad configuration files, and the small checks that raise it.

Shared by every YAML reader (vehicle, effects, runtime.yaml, calibrations), so that a
message always reads `FILE: KEY = VALUE: REASON`.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Mapping
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration file holds a bad value; the message names the file and the key."""

    def __init__(self, source: str, key: str, value: Any, reason: str):
        self.source, self.key, self.value, self.reason = source, key, value, reason
        shown = "" if value is None else f" = {value!r}"
        super().__init__(f"{source}: {key}{shown}: {reason}")


def check_keys(data: Mapping[str, Any], allowed: Iterable[str], required: Iterable[str],
               source: str, prefix: str = "") -> None:
    """Reject unknown keys and missing required keys, naming the first offender (an unknown
    key with the nearest allowed ones, difflib's "did you mean")."""
    allowed = tuple(allowed)
    for key in data:
        if key not in allowed:
            near = difflib.get_close_matches(str(key), allowed, n=3, cutoff=0.6)
            hint = f"; did you mean {' or '.join(map(repr, near))}?" if near else ""
            raise ConfigError(source, prefix + str(key), data[key],
                              f"unknown key (allowed: {', '.join(allowed)}){hint}")
    for key in required:
        if key not in data:
            raise ConfigError(source, prefix + key, None, "missing required key")


def real(data: Mapping[str, Any], key: str, source: str, prefix: str = "") -> float:
    """A finite number (bools are not numbers here)."""
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(source, prefix + key, value, "must be a finite number")
    return float(value)


def positive(data: Mapping[str, Any], key: str, source: str, prefix: str = "") -> float:
    value = real(data, key, source, prefix)
    if value <= 0:
        raise ConfigError(source, prefix + key, value, "must be positive")
    return value


def non_negative(data: Mapping[str, Any], key: str, source: str, prefix: str = "") -> float:
    value = real(data, key, source, prefix)
    if value < 0:
        raise ConfigError(source, prefix + key, value, "must not be negative")
    return value


def read_yaml(path) -> tuple[Any, str]:
    """The YAML data of a file and its name for messages; unreadable or bad YAML is a ConfigError."""
    source = str(path)
    try:
        with open(path) as f:
            text = f.read()
    except OSError as exc:
        raise ConfigError(source, "<file>", None, f"cannot be read: {exc.strerror}") from exc
    try:
        return yaml.load(text, Loader=YamlLoader), source
    except yaml.YAMLError as exc:
        raise ConfigError(source, "<file>", None, f"is not valid YAML: {exc}") from exc


class YamlLoader(yaml.SafeLoader):
    """SafeLoader that reads `5e-2` as a number, as YAML 1.2 does (1.1 wants `5.0e-2`)."""


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""", re.VERBOSE),
    list("-+0123456789."))
