"""Flight logs put on one time grid, with lost frames as gaps and floor samples marked.

Everything downstream works on grid ticks: row k of a log lands on tick round((t_k − t_0)/dt);
a tick without a row has no measurement (a lost frame) and keeps the previous row's
command (SPEC §10: a row's command is held until the next row). Nothing is interpolated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim import rotations
from sim.dynamics import Model
from sim.flightlog import FlightLog
from sim.replay import check_actuator_units


@dataclass(frozen=True)
class TrackConfig:
    """What counts as flight, and how long a flight must be to say anything."""

    floor_clearance_m: float = 0.03
    """Samples lower than this rest on (or touch) the floor: no flight dynamics there."""
    min_airborne_s: float = 4.0
    """A log with less airborne time than this is refused as too short."""
    period_tolerance: float = 0.01
    """Logs whose median periods differ by more than this fraction cannot share a grid."""


@dataclass
class Track:
    """One log on its grid of `dt`; arrays have one row per tick."""

    name: str
    dt: float
    time_s: np.ndarray
    """[G] time since the log's first row (battery sag counts from there)."""
    measured: np.ndarray
    """[G] bool: a pose was measured at this tick."""
    position: np.ndarray
    """[G, 3] measured position (NaN where not measured)."""
    quaternion: np.ndarray
    """[G, 4] measured attitude, unit, one hemisphere along the log (NaN where not measured)."""
    command: np.ndarray
    """[G, 4] motor command held over the tick."""
    vbat: np.ndarray | None
    """[G] battery voltage held over the tick, where the log has it."""
    airborne: np.ndarray
    """[G] bool: measured and above the floor clearance."""
    extra: dict = field(default_factory=dict)

    @property
    def ticks(self) -> int:
        return len(self.time_s)


def log_period(log: FlightLog) -> float:
    return float(np.median(np.diff(log.t)))


def make_track(log: FlightLog, model: Model, dt: float, config: TrackConfig = TrackConfig()) -> Track:
    """The log on a grid of `dt` (see the module docstring); refuses unusable logs."""
    check_actuator_units(model, log)
    t = log.t
    grid = np.round((t - t[0]) / dt).astype(int)
    keep = np.concatenate([[True], np.diff(grid) > 0])   # one row per tick
    rows, ticks = np.flatnonzero(keep), grid[keep]
    n = int(ticks[-1]) + 1
    row_at = np.full(n, -1)
    row_at[ticks] = rows
    held = np.maximum.accumulate(np.where(row_at >= 0, row_at, 0))
    measured = row_at >= 0
    position = np.full((n, 3), np.nan)
    quaternion = np.full((n, 4), np.nan)
    position[measured] = log.position[rows]
    quat = rotations.normalize(log.quaternion[rows])
    flip = np.concatenate([[1.0], np.sign(np.einsum("ij,ij->i", quat[1:], quat[:-1]))])
    quaternion[measured] = quat * np.cumprod(np.where(flip == 0, 1.0, flip))[:, None]
    vbat = log["vbat"][held] if "vbat" in log.columns else None
    if vbat is not None and not np.isfinite(vbat).all():
        vbat = None
    airborne = measured & (-np.nan_to_num(position[:, 2], nan=0.0) >= config.floor_clearance_m)
    airborne_s = airborne.sum() * dt
    if airborne_s < config.min_airborne_s:
        raise ValueError(f"{log.path}: only {airborne_s:.2f} s of the flight are above "
                         f"{config.floor_clearance_m} m; at least {config.min_airborne_s:g} s airborne "
                         "are needed to tell one effect from another (too short a flight)")
    return Track(str(log.path), dt, np.arange(n) * dt, measured, position, quaternion,
                 log.motors[held], vbat, airborne)


def make_tracks(logs: list[FlightLog], model: Model, config: TrackConfig = TrackConfig()) -> list[Track]:
    """All logs on one grid (the first log's median period)."""
    if not logs:
        raise ValueError("give at least one flight log")
    dt = log_period(logs[0])
    for log in logs[1:]:
        period = log_period(log)
        if abs(period - dt) > config.period_tolerance * dt:
            raise ValueError(f"{log.path}: control period {period:.4g} s differs from {logs[0].path}'s "
                             f"{dt:.4g} s; analyse logs of one rate together")
    return [make_track(log, model, dt, config) for log in logs]
