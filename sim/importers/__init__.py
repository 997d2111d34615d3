"""Importers: other programs' flight logs turned into our SPEC §10 flight log.

Each format has one module with one entry function that reads a file and returns an
`ImportedFlight` (columns in our frames and units, and a sidecar that says where
they came from and what was converted); `tools/import_log_cmd.py` writes it.
Formats: `nanobench` (CSV, Crazyflie + Vicon), `ulog` (PX4, needs pyulog, which is
imported only when a ULog file is read: `sim/` stays numpy-only at import).

Bad rows are dropped, never repaired: each drop is counted by reason in the sidecar
(`dropped_rows`), so a lost motion-capture frame stays a gap in time.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.flightlog import REQUIRED, FlightLogError, write_log

STANDARD_GRAVITY_MPS2 = 9.80665
"""The 'g' accelerometers report in (ISO 80000-3), not the simulator's 9.81."""
QUATERNION_NORM_TOLERANCE = 0.1
"""A logged quaternion whose norm is further than this from 1 is a corrupt row, not noise."""


@dataclass(frozen=True)
class ImportedFlight:
    """A flight in our schema, ready to be written as a SPEC §10 log."""

    columns: dict[str, np.ndarray]
    """Column name → values, one per kept row; the REQUIRED columns finite."""
    sidecar: dict[str, Any]
    """Source file, format, conversions, dropped rows, vehicle."""
    dropped_rows: Counter = field(default_factory=Counter)
    """Reason → number of source rows left out."""

    def __len__(self) -> int:
        return len(self.columns["t"])

    def write(self, path: str | Path) -> Path:
        """Write the log and its sidecar; refused (FlightLogError) where either is the source file."""
        return write_log(path, self.columns, self.sidecar)


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def keep_rows(columns: dict[str, np.ndarray], keep: np.ndarray) -> dict[str, np.ndarray]:
    return {name: values[keep] for name, values in columns.items()}


def drop_repeated_times(t: np.ndarray, source: str) -> tuple[np.ndarray, int]:
    """Mask of the rows to keep: a row whose time equals the previous one is a duplicate.

    Time running backwards cannot be repaired without guessing which rows are wrong,
    so it is an error that names the row (1-based data row, as a spreadsheet shows it).
    """
    steps = np.diff(t)
    back = np.flatnonzero(steps < 0)
    if back.size:
        k = int(back[0])
        raise FlightLogError(f"{source}: time goes backwards at data row {k + 2} "
                             f"(t = {t[k + 1]!r} after {t[k]!r})")
    keep = np.ones(len(t), dtype=bool)     # also for no rows at all
    keep[1:] = steps > 0
    return keep, int((~keep).sum())


def count_gaps(t: np.ndarray, factor: float = 1.5) -> int:
    """Number of intervals longer than `factor` × the median period (lost frames)."""
    if len(t) < 3:
        return 0
    steps = np.diff(t)
    return int((steps > factor * np.median(steps)).sum())


def import_sidecar(fmt: str, path: str | Path, t0: float, read: int, columns: dict[str, np.ndarray],
                   dropped: Counter, **extra: Any) -> dict[str, Any]:
    """The sidecar every importer writes: where the rows came from and what became of them."""
    return {"kind": "import", "format": fmt, "source_file": str(path), "source_sha256": file_sha256(path),
            "source_start_time_s": t0, "rows_read": read, "rows_written": len(columns["t"]),
            "dropped_rows": dict(dropped), "gaps": count_gaps(columns["t"]), **extra}


def unit_quaternions(q: np.ndarray) -> np.ndarray:
    """Mask of the rows of q [K, 4] that are unit quaternions (within QUATERNION_NORM_TOLERANCE)."""
    return np.abs(np.linalg.norm(np.nan_to_num(q), axis=1) - 1.0) <= QUATERNION_NORM_TOLERANCE


def check_rows_left(kept: int, read: int, dropped: Counter, source: str) -> None:
    """Refuse an import that kept too little: fewer than 2 rows, or under half the rows read.

    Called as soon as the bad rows are dropped (nothing after may assume a row is left) and
    again on the finished columns.
    """
    if read == 0:
        raise FlightLogError(f"{source}: no data rows, only a header")
    if kept < 2 or kept < 0.5 * read:
        reasons = ", ".join(f"{n} {why}" for why, n in dropped.most_common()) or "none"
        raise FlightLogError(f"{source}: only {kept} of {read} rows are usable (dropped: {reasons})")


def check_enough_rows(columns: dict[str, np.ndarray], read: int, dropped: Counter, source: str) -> None:
    """check_rows_left on the finished columns, which must hold every REQUIRED one."""
    check_rows_left(len(columns["t"]), read, dropped, source)
    missing = [c for c in REQUIRED if c not in columns]
    if missing:   # a bug in an importer, not bad input
        raise AssertionError(f"importer produced no {', '.join(missing)}")
