"""The page's data: each log reduced to the traces it can draw, grouped into panels.

`payload(flights, config)` is pure: SPEC §10 logs (with the SITL truth paired to a runtime
log, when there is one) in, a plain mapping out, which `flightview.page` embeds as JSON.
Times count from each log's first row (its truth shifted with it), so flights of different
starts overlay. The panels come from one table, PANELS: a panel is shown when at least one
log has one of its traces, a trace of a log only when that log has its columns.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightview import series
from sim import rotations
from sim.flightlog import FlightLog

MAX_WAYPOINTS = 100
"""More distinct targets than this in a log are a moving target, not waypoints."""
TARGET = ("target_x", "target_y", "target_z")
ESTIMATE = ("est_x", "est_y", "est_z")
SOLID, DASHED, DOTTED = "solid", "dashed", "dotted"


@dataclass(frozen=True)
class Flight:
    """One log to show, and the truth it is compared with (a SITL runtime log's truth.csv)."""

    log: FlightLog
    name: str
    """The name the page gives it (unique among the logs shown)."""
    truth: FlightLog | None = None


@dataclass(frozen=True)
class Shown:
    """A log (or its truth) at the resolution the page draws it."""

    log: FlightLog
    t0: float
    """The time [s] that becomes 0 on the page (the flight's first row)."""
    index: np.ndarray
    """The rows drawn."""
    gaps: series.Gaps
    stride: int

    @classmethod
    def of(cls, log: FlightLog, t0: float, max_points: int) -> Shown:
        stride = series.stride_for(len(log), max_points)
        index = series.shown_rows(len(log), stride)
        return cls(log, t0, index, series.gaps(log.t, index, stride), stride)

    def line(self, values: np.ndarray) -> list[float | None]:
        """Full-resolution `values` (one per row) at the drawn rows, broken at the gaps."""
        return series.with_breaks(np.asarray(values, dtype=float)[self.index], self.gaps.breaks)

    @property
    def times(self) -> list[float | None]:
        return self.line(self.log.t - self.t0)


@dataclass(frozen=True)
class Sources:
    """What a trace may draw from: the log and, for SITL, the true state."""

    log: FlightLog
    truth: FlightLog | None

    def column(self, name: str) -> np.ndarray | None:
        return self.log.columns.get(name)

    def euler_deg(self, axis: int) -> np.ndarray:
        return np.rad2deg(rotations.to_euler(rotations.normalize(self.log.quaternion))[:, axis])

    def estimate_error_m(self) -> np.ndarray | None:
        """|estimated − true position| [m] at the log's rows (the truth interpolated on them;
        NaN outside the truth's time or where the estimate is not valid)."""
        if self.truth is None or not all(c in self.log.columns for c in ESTIMATE):
            return None
        t, truth = self.log.t, self.truth
        true = np.column_stack([np.interp(t, truth.t, truth[c], left=np.nan, right=np.nan) for c in "xyz"])
        error = np.linalg.norm(self.log.stack(ESTIMATE) - true, axis=1)
        valid = self.log.columns.get("est_valid")
        return error if valid is None else np.where(valid > 0.5, error, np.nan)


@dataclass(frozen=True)
class Trace:
    """One line of a panel: a label, a dash style, and how to get its values."""

    label: str
    style: str
    values: Callable[[Sources], np.ndarray | None]
    """Values at the log's rows, or None when the log cannot draw it."""
    on_truth: bool = False
    """The values are at the truth's rows (the truth's own clock) instead."""


def column(name: str, on_truth: bool = False) -> Callable[[Sources], np.ndarray | None]:
    def get(sources: Sources) -> np.ndarray | None:
        if on_truth:
            return None if sources.truth is None else sources.truth.columns.get(name)
        return sources.column(name)
    return get


def euler(axis: int) -> Callable[[Sources], np.ndarray]:
    return lambda sources: sources.euler_deg(axis)


@dataclass(frozen=True)
class Panel:
    """One time plot: a quantity, every log's traces of it."""

    group: str
    """The heading it is shown under (a group's panels are consecutive in PANELS)."""
    id: str
    """Its name in the page (`data-panel`)."""
    label: str
    """The quantity and its unit, as the panel shows it."""
    traces: tuple[Trace, ...]


def _position(axis: str, words: str) -> Panel:
    return Panel("Position (NED)", axis, f"{axis} {words} [m]", (
        Trace("measured", SOLID, column(axis)), Trace("target", DASHED, column(f"target_{axis}"))))


def _motor(i: int) -> Panel:
    return Panel("Motors", f"m{i}", f"motor {i}", (
        Trace("command", SOLID, column(f"m{i}")), Trace("rotor speed [rad/s]", DOTTED, column(f"w{i}"))))


def _estimated(name: str, label: str) -> Panel:
    return Panel("Estimate against truth", f"est_{name}", label, (
        Trace("true", SOLID, column(name, on_truth=True), on_truth=True),
        Trace("estimate", DASHED, lambda s: None if s.truth is None else s.column(f"est_{name}"))))


PANELS: tuple[Panel, ...] = (
    _position("x", "north"), _position("y", "east"), _position("z", "down"),
    Panel("Attitude", "roll", "roll φ [deg]", (Trace("measured", SOLID, euler(0)),)),
    Panel("Attitude", "pitch", "pitch θ [deg]", (Trace("measured", SOLID, euler(1)),)),
    Panel("Attitude", "yaw", "yaw ψ [deg]", (Trace("measured", SOLID, euler(2)),)),
    *(_motor(i) for i in range(1, 5)),
    Panel("Estimate against truth", "est_error", "|estimated − true position| [m]",
          (Trace("error", SOLID, lambda s: s.estimate_error_m()),)),
    _estimated("u", "u body forward [m/s]"), _estimated("v", "v body right [m/s]"),
    _estimated("w", "w body down [m/s]"), _estimated("p", "p roll rate [rad/s]"),
    _estimated("q", "q pitch rate [rad/s]"), _estimated("r", "r yaw rate [rad/s]"),
)
"""Every panel the page can show, in page order; a group's panels stay together."""


def motor_unit(log: FlightLog) -> str:
    """The unit of a log's motor commands, from its sidecar's vehicle (SPEC §3's actuator)."""
    actuator = (log.sidecar.get("vehicle") or {}).get("actuator") or {}
    if actuator.get("kind") == "rad_s":
        return "rad/s"
    if "min" in actuator and "max" in actuator:
        return f"{actuator.get('kind', 'command')} {actuator['min']:g}…{actuator['max']:g}"
    return "the vehicle's unit"


def mode_names(log: FlightLog) -> list[str]:
    """Names of the `mode` column's codes: the sidecar's `modes` list (the runtime's), else
    'mode N'."""
    names = log.sidecar.get("modes")
    return [str(n) for n in names] if isinstance(names, list) else []


def modes(shown: Shown) -> list[list]:
    """[t_start, t_end, name] of each supervisor mode run, at full resolution."""
    codes = shown.log.columns.get("mode")
    if codes is None:
        return []
    names = mode_names(shown.log)
    return [[a - shown.t0, b - shown.t0, names[c] if 0 <= c < len(names) else f"mode {c}"]
            for a, b, c in series.runs(shown.log.t, codes)]


def describe(log: FlightLog) -> str:
    """One line on where a log comes from, from its sidecar."""
    side = log.sidecar
    words = [str(side.get("kind", "log"))]
    for key in ("scenario", "trajectory", "controller", "format"):
        if side.get(key) and str(side[key]) not in words:
            words.append(str(side[key]))
    vehicle = (side.get("vehicle") or {}).get("name")
    if vehicle:
        words.append(f"vehicle {vehicle}")
    return ", ".join(words)


def _round(values: list[float | None], digits: int) -> list[float | None]:
    return [None if v is None else float(f"{v:.{digits}g}") for v in values]


def log_entry(flight: Flight, shown: Shown, time_key: int, truth_key: int | None) -> dict:
    log = flight.log
    position = log.position
    targets = series.waypoints(log.stack(TARGET), MAX_WAYPOINTS) if all(c in log.columns for c in TARGET) \
        else np.zeros((0, 3))
    return {
        "name": flight.name, "file": str(log.path), "description": describe(log),
        "rows": len(log), "shown": int(len(shown.index)), "stride": shown.stride,
        "duration_s": float(log.t[-1] - log.t[0]), "motor_unit": motor_unit(log),
        "gaps": shown.gaps.count, "longest_gap_s": shown.gaps.longest_s,
        "break_above_s": shown.gaps.break_above_s,
        "truth": None if flight.truth is None else str(flight.truth.path),
        "time": time_key, "truth_time": truth_key, "modes": modes(shown),
        "path": {"north": _round(shown.line(position[:, 0]), 5),
                 "east": _round(shown.line(position[:, 1]), 5),
                 "up": _round(shown.line(-position[:, 2]), 5)},
        "waypoints": [[float(n), float(e), float(-d)] for n, e, d in targets],
    }


def payload(flights: Sequence[Flight], max_points: int, title: str) -> dict:
    """The page's data for `flights` (at most `max_points` rows drawn per log and per truth)."""
    if not flights:
        raise ValueError("no flight log to show")
    times: list[list[float | None]] = []
    logs, traces = [], {panel.id: [] for panel in PANELS}
    for k, flight in enumerate(flights):
        t0 = float(flight.log.t[0])
        shown = Shown.of(flight.log, t0, max_points)
        times.append(_round(shown.times, 7))
        truth_shown, truth_key = None, None
        if flight.truth is not None:
            truth_shown = Shown.of(flight.truth, t0, max_points)
            times.append(_round(truth_shown.times, 7))
            truth_key = len(times) - 1
        logs.append(log_entry(flight, shown, len(times) - 1 - (truth_key is not None), truth_key))
        sources = Sources(flight.log, flight.truth)
        for panel in PANELS:
            for trace in panel.traces:
                values = trace.values(sources)
                on = truth_shown if trace.on_truth else shown
                if values is None or on is None or not np.isfinite(values).any():
                    continue
                traces[panel.id].append({"log": k, "label": trace.label, "style": trace.style,
                                         "time": truth_key if trace.on_truth else logs[-1]["time"],
                                         "values": _round(on.line(values), 5)})
    groups: list[dict] = []
    for panel in PANELS:
        if not traces[panel.id]:
            continue
        if not groups or groups[-1]["title"] != panel.group:
            groups.append({"title": panel.group, "panels": []})
        label = panel.label
        if panel.group == "Motors":
            units = sorted({entry["motor_unit"] for entry in logs})
            label += f" [{units[0]}]" if len(units) == 1 else " [each log's actuator unit]"
        groups[-1]["panels"].append({"id": panel.id, "label": label, "traces": traces[panel.id]})
    return {"title": title, "max_points": max_points, "logs": logs, "times": times, "groups": groups}


def unique_names(paths: Sequence[str | Path]) -> list[str]:
    """A short name per path: the file's stem, with as many parent folders as make it unique."""
    paths = [Path(p).resolve() for p in paths]
    depth = 1
    while True:
        names = ["/".join(p.with_suffix("").parts[-depth:]) for p in paths]
        if len(set(names)) == len(names) or depth > max(len(p.parts) for p in paths):
            return names
        depth += 1
