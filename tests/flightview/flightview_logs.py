"""Flight logs for the flight page's tests: a SITL output folder (runtime log under logs/ and
the simulator's truth.csv beside it) and an imported log with lost frames, as real files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.flightlog import write_log

MODES = ["DISARMED", "ARMED", "FLYING", "FAILSAFE", "TERMINATED"]
WAYPOINTS = np.array([[0.5, 0.5, -1.0], [-0.5, 0.5, -1.5], [0.0, 0.0, -1.0]])


def hover_columns(t: np.ndarray, radius: float) -> dict[str, np.ndarray]:
    """SPEC §10's required columns of a vehicle circling at 1 m altitude, level, motors at hover."""
    n = len(t)
    return {"t": t, "x": radius * np.cos(t), "y": radius * np.sin(t), "z": -1.0 + 0.1 * np.sin(3 * t),
            "qw": np.cos(0.05 * np.sin(t)), "qx": np.sin(0.05 * np.sin(t)),
            "qy": np.zeros(n), "qz": np.zeros(n),
            **{f"m{i}": 588.0 + i + 5 * np.sin(t + i) for i in range(1, 5)}}


def write_sitl(folder: Path, rows: int = 600, period_s: float = 0.02) -> Path:
    """DIR/logs/flight-1.csv (kind runtime: estimates, targets, modes) and DIR/truth.csv; the log."""
    t = np.arange(rows) * period_s
    base = hover_columns(t, 0.5)
    segment = np.minimum(np.arange(rows) * len(WAYPOINTS) // rows, len(WAYPOINTS) - 1)
    target = WAYPOINTS[segment]
    truth = {**base, "u": 0.2 * np.cos(t), "v": 0.2 * np.sin(t), "w": np.zeros(rows),
             "p": 0.1 * np.sin(2 * t), "q": np.zeros(rows), "r": np.zeros(rows),
             "target_x": target[:, 0], "target_y": target[:, 1], "target_z": target[:, 2]}
    mode = np.full(rows, 2.0)
    mode[:20], mode[20:25], mode[-10:] = 0, 1, 3                      # disarmed, armed, …, failsafe
    log = {**base, **{f"est_{c}": truth[c] + 0.001 for c in ("x", "y", "z", "u", "v", "w", "p", "q", "r")},
           "est_valid": np.ones(rows), "target_x": target[:, 0], "target_y": target[:, 1],
           "target_z": target[:, 2], "mode": mode}
    write_log(folder / "truth.csv", truth, {"kind": "sitl-truth", "waypoints": WAYPOINTS.tolist()})
    return write_log(folder / "logs" / "flight-1.csv", log, {
        "kind": "runtime", "modes": MODES, "controller": "pid",
        "vehicle": {"name": "thesis-quad", "actuator": {"kind": "rad_s", "min": 100, "max": 750}}})


def write_imported(path: Path, rows: int = 400, hole: slice = slice(150, 170)) -> Path:
    """A log of the required columns only at 100 Hz, rows `hole` lost (a gap in time)."""
    t = np.arange(rows) * 0.01
    keep = np.ones(rows, bool)
    keep[hole] = False
    columns = {name: values[keep] for name, values in hover_columns(t, 0.3).items()}
    return write_log(path, columns, {"kind": "import", "format": "nanobench",
                                     "vehicle": {"name": "crazyflie21", "actuator": {
                                         "kind": "thrust_poly", "min": 0, "max": 65535}}})
