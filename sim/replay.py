"""Open-loop replay: the logged motor commands fed through the model (`quad replay`).

This is how a model is compared with a measured flight. The model starts from the
log's first measured state — pose as measured, velocities and rates differentiated
from the first samples — and, with a horizon, re-starts from the measurement every
`horizon_s`, because an unstable vehicle flown open loop diverges within seconds.
"""

from __future__ import annotations

import math

import numpy as np

from sim import rotations
from sim.dynamics import Model, step
from sim.flightlog import FlightLog
from sim.state import MOTOR, POS, QUAT, RATE, VEL


def local_derivative(t: np.ndarray, values: np.ndarray, k: int, half_width: int = 2) -> np.ndarray:
    """d values / dt at sample k from a quadratic fitted to up to 2·half_width+1 samples.

    Works at the ends of the log and across uneven spacing (lost frames).
    """
    lo, hi = max(0, k - half_width), min(len(t), k + half_width + 1)
    if hi - lo < 2:
        raise ValueError("need at least two samples to differentiate")
    dt = t[lo:hi] - t[k]
    degree = min(2, hi - lo - 1)
    basis = np.vander(dt, degree + 1, increasing=True)   # 1, dt, dt²
    coeffs, *_ = np.linalg.lstsq(basis, values[lo:hi], rcond=None)
    return coeffs[1]


def state_from_measurement(model: Model, log: FlightLog, k: int) -> np.ndarray:
    """The model state [1, dim] at log row k: measured pose, differentiated velocities."""
    t, pos, quat = log.t, log.position, rotations.normalize(log.quaternion)
    lo, hi = max(0, k - 2), min(len(t), k + 3)
    window = quat[lo:hi] * np.sign(quat[lo:hi] @ quat[k])[:, None]   # one hemisphere
    q_dot = local_derivative(t[lo:hi], window, k - lo)
    v_world = local_derivative(t, pos, k)
    rot = rotations.rotation_matrix(quat[k])
    state = np.zeros((1, model.dim))
    state[0, POS] = pos[k]
    state[0, QUAT] = quat[k]
    state[0, VEL] = rot.T @ v_world
    state[0, RATE] = rotations.body_rates(quat[k], q_dot)
    if model.dim > 13:
        measured = [f"w{i}" for i in range(1, 5)]
        use_measured = model.vehicle.actuator.kind == "rad_s" and all(c in log.columns for c in measured)
        state[0, MOTOR] = log.stack(measured)[k] if use_measured else log.motors[k]
    return state


def check_actuator_units(model: Model, log: FlightLog) -> None:
    """Refuse a log whose commands cannot be in this vehicle's actuator unit."""
    cmd = log.motors
    span = model.cmd_max - model.cmd_min
    outside = (cmd < model.cmd_min - 0.05 * span) | (cmd > model.cmd_max + 0.05 * span)
    if outside.mean() > 0.01:
        raise ValueError(
            f"{log.path}: motor commands span {cmd.min():.4g}..{cmd.max():.4g} but the vehicle "
            f"'{model.vehicle.name}' ({model.vehicle.source}) takes {model.vehicle.actuator.kind} "
            f"commands in {model.cmd_min:.4g}..{model.cmd_max:.4g}: does the vehicle match the log's units?")


def replay(model: Model, log: FlightLog, horizon_s: float | None = None,
           max_step_s: float | None = None) -> dict[str, np.ndarray]:
    """Simulated flight, one row per log row, in the log's schema (+ `restart`, u v w p q r).

    Each row's command is held until the next row's time (zero-order hold); a long gap
    is integrated in sub-steps no longer than `max_step_s` (default: the median period).
    """
    if horizon_s is not None and horizon_s <= 0:
        raise ValueError(f"--horizon must be positive, got {horizon_s}")
    check_actuator_units(model, log)
    t, cmd = log.t, log.motors
    vbat = log.columns.get("vbat")
    base = float(np.median(np.diff(t))) if max_step_s is None else max_step_s
    out = np.zeros((len(t), model.dim))
    restart = np.zeros(len(t))
    x = state_from_measurement(model, log, 0)
    next_restart = math.inf if horizon_s is None else t[0] + horizon_s
    restart[0] = 1
    for k in range(len(t)):
        if t[k] >= next_restart - 1e-9:
            x = state_from_measurement(model, log, k)
            restart[k] = 1
            next_restart = t[k] + horizon_s
        out[k] = x[0]
        if k + 1 < len(t):
            dt = t[k + 1] - t[k]
            volts = None if vbat is None else vbat[k]
            x = step(model, x, cmd[k:k + 1], dt, t=t[k] - t[0],
                     substeps=max(1, math.ceil(dt / base - 1e-6)), vbat=volts)
    cols = {"t": t.copy()}
    for names, sl in ((("x", "y", "z"), POS), (("qw", "qx", "qy", "qz"), QUAT),
                      (("u", "v", "w"), VEL), (("p", "q", "r"), RATE)):
        cols.update({name: out[:, sl][:, i] for i, name in enumerate(names)})
    cols.update({f"m{i + 1}": cmd[:, i].copy() for i in range(4)})
    cols["restart"] = restart
    return cols
