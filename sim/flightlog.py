"""The flight log (SPEC §10): one CSV format for measured and simulated flights.

A header row, one row per control tick, required columns first; a JSON sidecar
`<log>.json` beside it with the vehicle, configuration and start time. Rows are
flushed as they are written, so a killed writer leaves every finished row on disk.
numpy and the standard library only: the onboard runtime writes logs with this too.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from schema import to_plain

REQUIRED = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "m1", "m2", "m3", "m4")
OPTIONAL = ("w1", "w2", "w3", "w4", "vbat", "gx", "gy", "gz", "ax", "ay", "az")
QUATERNION_NORM_MIN = 0.5
"""A row whose quaternion is shorter than this (a zero quaternion, written for a lost pose) has no
attitude; writers log unit quaternions, and every reader normalises small deviations away."""
POSITION = ("x", "y", "z")
QUATERNION = ("qw", "qx", "qy", "qz")
MOTORS = ("m1", "m2", "m3", "m4")


class FlightLogError(ValueError):
    """A log that cannot be used; the message names the file and what is wrong."""


def sidecar_path(log_path: str | Path) -> Path:
    return Path(log_path).with_suffix(".json")


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name one file: equal once resolved (links, `..`), or one file on disk."""
    a, b = Path(a), Path(b)
    try:
        if a.resolve() == b.resolve():
            return True
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except (OSError, RuntimeError):       # a symbolic-link loop, a path the OS refuses
        return os.path.abspath(a) == os.path.abspath(b)


def check_not_overwriting(outputs: Iterable[str | Path], inputs: Iterable[str | Path]) -> None:
    """Refuse, naming both, an output path that is one of the inputs (a log or its sidecar)."""
    inputs = [Path(p) for p in inputs]
    for output in outputs:
        for given in inputs:
            if same_file(output, given):
                raise FlightLogError(f"{output}: the same file as the input {given}; writing it would "
                                     "overwrite it (choose another output path)")


SOURCE_KEYS = {"source_file": False, "source_log": True}
"""Sidecar keys naming the file a log was made from → whether that file is a flight log (whose
own sidecar is then an input too): an import's source, a replay's measured flight."""


def check_output_paths(path: str | Path, sidecar: dict[str, Any]) -> None:
    """Refuse a log `path` whose writing would overwrite its own sidecar or what it was made from.

    The sidecar is `<log>.json`, so a log named `.json` would be replaced by it (or replace
    it); the inputs are those the sidecar names under SOURCE_KEYS.
    """
    path = Path(path)
    side = sidecar_path(path)
    if same_file(path, side):
        raise FlightLogError(f"{path}: a flight log cannot be named .json: its sidecar {side} "
                             "would be the same file (name it .csv)")
    inputs = []
    for key, is_log in SOURCE_KEYS.items():
        source = sidecar.get(key) if isinstance(sidecar, dict) else None
        if isinstance(source, (str, Path)):
            inputs += [Path(source)] + ([sidecar_path(source)] if is_log else [])
    check_not_overwriting([path, side], inputs)


def ordered_columns(names: Iterable[str]) -> list[str]:
    """Required columns first (SPEC order), then the optional ones, then the rest as given."""
    names = list(names)
    missing = [c for c in REQUIRED if c not in names]
    if missing:
        raise FlightLogError(f"a flight log needs the columns {', '.join(missing)}")
    known = [c for c in REQUIRED + OPTIONAL if c in names]
    return known + [c for c in names if c not in known]


class FlightLogWriter:
    """Streams rows to `path` (flushed per row) and writes the sidecar at once."""

    def __init__(self, path: str | Path, columns: Sequence[str], sidecar: dict[str, Any]):
        self.path = Path(path)
        check_output_paths(self.path, sidecar)
        self.columns = ordered_columns(columns)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        sidecar_path(self.path).write_text(json.dumps(to_plain(sidecar), indent=2) + "\n")
        self._file = open(self.path, "w", newline="")
        self._file.write(",".join(self.columns) + "\n")
        self._file.flush()

    def write_rows(self, rows: np.ndarray) -> None:
        """Rows [K, len(columns)] in `columns` order."""
        buffer = io.StringIO()
        np.savetxt(buffer, np.atleast_2d(rows), delimiter=",", fmt="%.10g")
        self._file.write(buffer.getvalue())
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_log(path: str | Path, columns: dict[str, np.ndarray], sidecar: dict[str, Any]) -> Path:
    """Write a whole flight: `columns` maps each column name to an array of length K."""
    with FlightLogWriter(path, list(columns), sidecar) as writer:
        writer.write_rows(np.column_stack([np.asarray(columns[c], dtype=float) for c in writer.columns]))
    return Path(path)


@dataclass(frozen=True)
class FlightLog:
    """A flight read from disk; `columns` holds every column, known or not."""

    path: Path
    columns: dict[str, np.ndarray]
    sidecar: dict[str, Any]
    truncated_last_row: bool = False
    """The file ended in a partial row (a writer killed mid-line), which was left out."""

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["t"])

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    def stack(self, names: Sequence[str]) -> np.ndarray:
        return np.column_stack([self.columns[n] for n in names])

    @property
    def position(self) -> np.ndarray:
        return self.stack(POSITION)

    @property
    def quaternion(self) -> np.ndarray:
        return self.stack(QUATERNION)

    @property
    def motors(self) -> np.ndarray:
        return self.stack(MOTORS)


ULOG_MAGIC = b"ULog\x01\x12\x35"
"""The first bytes of a PX4 ULog file."""
NANOBENCH_COLUMNS = ("px", "py", "pz", "qx", "qy", "qz", "qw", "motor_motor_m1")
"""Columns of a NanoBench CSV (Crazyflie + Vicon) that a SPEC §10 log does not have."""


def import_hint(path: Path, header: list[str] | None) -> str:
    """'' or, for a file in a format `quad import-log` converts, how to convert it."""
    if header is None:
        try:
            with open(path, "rb") as f:
                is_ulog = f.read(len(ULOG_MAGIC)) == ULOG_MAGIC
        except OSError:
            return ""
        fmt = "ulog" if is_ulog else None
    else:
        fmt = "nanobench" if all(c in header for c in NANOBENCH_COLUMNS) else None
    if fmt is None:
        return ""
    return (f"; it looks like a {'PX4 ULog' if fmt == 'ulog' else 'NanoBench'} file: convert it first with "
            f"`quad import-log --format {fmt} {path} --out LOG.csv`")


def read_log(path: str | Path) -> FlightLog:
    """Read and check a SPEC §10 log: required columns, numbers, quaternions that are attitudes
    (norm at least QUATERNION_NORM_MIN), strictly increasing t, a sidecar that is a JSON object.
    A file `quad import-log` would convert (NanoBench, ULog) is refused with that command."""
    path = Path(path)
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            rows = list(reader)
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot be read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise FlightLogError(f"{path}: not a text CSV file ({exc.reason}){import_hint(path, None)}") from None
    if not header:
        raise FlightLogError(f"{path}: empty file, expected a header row")
    header = [h.strip() for h in header]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise FlightLogError(f"{path}: missing required column(s) {', '.join(missing)}"
                             f"{import_hint(path, header)}")
    dropped_last = bool(rows) and len(rows[-1]) != len(header)
    if dropped_last:   # a writer killed mid-line leaves a partial last row: not data
        rows = rows[:-1]
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise FlightLogError(f"{path}: row {i + 2} has {len(row)} values, header has {len(header)}")
    if len(rows) < 2:
        raise FlightLogError(f"{path}: {len(rows)} data row(s); a flight needs at least 2")
    try:
        data = np.array([[float(v) if v.strip() else math.nan for v in row] for row in rows])
    except ValueError as exc:
        raise FlightLogError(f"{path}: a value is not a number ({exc})") from exc
    columns = {name: data[:, i] for i, name in enumerate(header)}
    t = columns["t"]
    for name in REQUIRED:
        bad = np.flatnonzero(~np.isfinite(columns[name]))
        if bad.size:
            raise FlightLogError(f"{path}: column {name} is not finite at row {bad[0] + 2}")
    norm = np.linalg.norm(np.column_stack([columns[c] for c in QUATERNION]), axis=1)
    short = np.flatnonzero(norm < QUATERNION_NORM_MIN)
    if short.size:
        raise FlightLogError(f"{path}: {short.size} of {len(t)} rows have no attitude (quaternion norm "
                             f"under {QUATERNION_NORM_MIN}), the first row {short[0] + 2} "
                             f"(norm {norm[short[0]]:.3g})")
    steps = np.diff(t)
    if (steps <= 0).any():
        k = int(np.flatnonzero(steps <= 0)[0])
        raise FlightLogError(f"{path}: time is not increasing at row {k + 3} "
                             f"(t = {float(t[k + 1])!r} after {float(t[k])!r})")
    return FlightLog(path, columns, read_sidecar(path), truncated_last_row=dropped_last)


def read_sidecar(log_path: str | Path) -> dict[str, Any]:
    """The sidecar of a log ({} if there is none), which must be a JSON object."""
    side = sidecar_path(log_path)
    if same_file(side, log_path) or not side.exists():    # a log named .json is its own "sidecar"
        return {}
    try:
        sidecar = json.loads(side.read_text())
    except OSError as exc:
        raise FlightLogError(f"{side}: the log's sidecar cannot be read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise FlightLogError(f"{side}: the log's sidecar is not a text file ({exc.reason})") from exc
    except json.JSONDecodeError as exc:
        raise FlightLogError(f"{side}: the log's sidecar is not valid JSON ({exc})") from exc
    check_sidecar(sidecar, side)
    return sidecar


def check_sidecar(sidecar: Any, side: str | Path, mappings: Sequence[str] = ()) -> None:
    """Refuse a sidecar that is not a JSON object, or whose entries `mappings` are not objects.

    `mappings` are the dotted keys a reader looks into ("vehicle.actuator"); an absent or
    null one passes. Each reader names its own: a sidecar holds what its writer chose.
    """
    if not isinstance(sidecar, dict):
        raise FlightLogError(f"{side}: the log's sidecar must be a JSON object, "
                             f"not {_json_type(sidecar)}")
    for key in mappings:
        entry: Any = sidecar
        for part in key.split("."):
            entry = entry.get(part) if isinstance(entry, dict) else None
        if entry is not None and not isinstance(entry, dict):
            raise FlightLogError(f"{side}: the sidecar's '{key}' must be a JSON object, "
                                 f"not {_json_type(entry)}")


def _json_type(value: Any) -> str:
    names = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", int: "a number",
             float: "a number"}
    return "null" if value is None else names.get(type(value), type(value).__name__)


