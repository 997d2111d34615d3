"""Declarative configuration: dataclass fields that carry their bounds, unit and doc.

    @dataclass(frozen=True)
    class Mocap:
        rate_hz: float = param(100.0, low=0, low_open=True, unit="Hz", doc="nominal frame rate")

    load(Mocap, {"rate_hz": 250}, "runtime.yaml", "mocap.")   # validated, typed
    to_plain(config)                                           # JSON-ready data

A field's `param` is read by the one YAML loader (`load`), by the check of options built in
Python (`check_fields`), and by the command-line generator (`schema.cli`), so a bound is
written once. Nothing here imports the rest of the project.
"""

from schema.errors import ConfigError, read_yaml
from schema.fields import NON_NEGATIVE, POSITIVE, Invalid, Param, check_fields, param, spec
from schema.load import load
from schema.plain import to_plain

__all__ = ["NON_NEGATIVE", "POSITIVE", "ConfigError", "Invalid", "Param", "check_fields", "load", "param",
           "read_yaml", "spec", "to_plain"]
