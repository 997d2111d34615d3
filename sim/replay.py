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
from sim.flightlog import FlightLog, check_sidecar, sidecar_path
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


def _pose_residuals(model: Model, log: FlightLog, k: int, starts: np.ndarray, rows: int,
                    base_dt: float) -> np.ndarray:
    """Residuals [B, 6·rows] of B candidate states at row k flown over the next `rows` rows.

    Position in units of 1 mm, attitude (small rotation vector) in units of 0.2°: the
    scale of motion-capture noise, so both count alike.
    """
    t, cmd = log.t, log.motors
    meas_pos, meas_quat = log.position, rotations.normalize(log.quaternion)
    x = starts
    out = []
    for j in range(k + 1, k + 1 + rows):
        dt = t[j] - t[j - 1]
        x = step(model, x, np.repeat(cmd[j - 1:j], len(x), axis=0), dt, t=t[j - 1] - t[0],
                 substeps=max(1, math.ceil(dt / base_dt - 1e-6)))
        turn = rotations.multiply(rotations.conjugate(meas_quat[j]), x[:, QUAT])
        out.append((x[:, POS] - meas_pos[j]) / 1e-3)
        out.append(2.0 * turn[:, 1:] * np.sign(turn[:, :1]) / np.deg2rad(0.2))
    return np.concatenate(out, axis=1)


def refine_velocities(model: Model, log: FlightLog, k: int, state: np.ndarray,
                      window_s: float = 0.2, iterations: int = 3) -> np.ndarray:
    """Improve the differentiated u v w p q r at row k by fitting the model to the next poses.

    Differentiation alone is biased where the angular acceleration jumps (a new command,
    a new waypoint); a few Gauss-Newton steps on the six velocities, flying the logged
    commands over `window_s`, remove most of it. Returns the refined state [1, dim].
    """
    t = log.t
    rows = int(np.searchsorted(t, t[k] + window_s + 1e-9) - 1 - k)
    if rows < 2:
        return state
    base_dt = float(np.median(np.diff(t[k:k + rows + 1])))
    free = list(range(VEL.start, VEL.stop)) + list(range(RATE.start, RATE.stop))
    eps = 1e-4
    x = best = state.copy()
    cost = math.inf
    for _ in range(iterations):
        trials = np.repeat(x, len(free) + 1, axis=0)
        trials[np.arange(1, len(free) + 1), free] += eps
        with np.errstate(all="ignore"):
            res = _pose_residuals(model, log, k, trials, rows, base_dt)
            new_cost = float(np.sum(res[0] ** 2))
        if not np.isfinite(res).all() or new_cost > cost:
            # the model flies off (a stiff vehicle, a bad start) or the last step made it
            # worse: keep the best start found so far rather than a diverged one
            return best
        best, cost = x.copy(), new_cost
        jac = (res[1:] - res[0]).T / eps
        delta, *_ = np.linalg.lstsq(jac, -res[0], rcond=None)
        x[0, free] += delta
        if np.abs(delta).max() < 1e-6:
            break
    return x


def check_actuator_units(model: Model, log: FlightLog) -> None:
    """Refuse a log whose commands cannot be in this vehicle's actuator unit.

    Three tests, any of which refuses: the sidecar names another actuator kind; the
    commands leave the vehicle's command range; or, read in the vehicle's unit, they
    never come near carrying its weight (rad/s read as PWM gives ~1 % of it).
    """
    vehicle = model.vehicle
    act = vehicle.actuator
    cmd = log.motors
    where = (f"{log.path}: the vehicle '{vehicle.name}' ({vehicle.source}) takes {act.kind} commands "
             f"in {model.cmd_min:.4g}..{model.cmd_max:.4g}")
    check_sidecar(log.sidecar, sidecar_path(log.path), ("vehicle", "vehicle.actuator"))
    logged_kind = ((log.sidecar.get("vehicle") or {}).get("actuator") or {}).get("kind")
    if logged_kind is not None and logged_kind != act.kind:
        raise ValueError(f"{where}, but the log's sidecar says {logged_kind}: the units do not match")
    span = model.cmd_max - model.cmd_min
    outside = (cmd < model.cmd_min - 0.05 * span) | (cmd > model.cmd_max + 0.05 * span)
    if outside.mean() > 0.01:
        raise ValueError(f"{where}, but the log's commands span {cmd.min():.4g}..{cmd.max():.4g}: "
                         "does the vehicle match the log's units?")
    weight = vehicle.mass_kg * vehicle.gravity_mps2
    lift = act.thrust(np.clip(cmd, model.cmd_min, model.cmd_max)).sum(axis=1)
    strongest = float(np.percentile(lift, 90))
    if not 0.25 * weight <= strongest <= 4.0 * weight:
        raise ValueError(f"{where}; read in those units the log's commands give {strongest / weight:.3g} "
                         "times its weight in thrust: does the vehicle match the log's units?")


def replay(model: Model, log: FlightLog, horizon_s: float | None = None,
           max_step_s: float | None = None, fit_window_s: float = 0.2) -> dict[str, np.ndarray]:
    """Simulated flight, one row per log row, in the log's schema (+ `restart`, u v w p q r).

    Each row's command is held until the next row's time (zero-order hold); a long gap
    is integrated in sub-steps no longer than `max_step_s` (default: the median period).
    Each start's velocities are fitted to the poses of the next `fit_window_s` (see
    `refine_velocities`); 0 trusts differentiation alone.
    """
    if horizon_s is not None and horizon_s <= 0:
        raise ValueError(f"--horizon must be positive, got {horizon_s}")
    check_actuator_units(model, log)
    t, cmd = log.t, log.motors
    vbat = log.columns.get("vbat")
    base = float(np.median(np.diff(t))) if max_step_s is None else max_step_s
    out = np.zeros((len(t), model.dim))
    restart = np.zeros(len(t))
    def start_at(k: int) -> np.ndarray:
        x0 = state_from_measurement(model, log, k)
        return refine_velocities(model, log, k, x0, fit_window_s) if fit_window_s > 0 else x0

    x = start_at(0)
    next_restart = math.inf if horizon_s is None else t[0] + horizon_s
    restart[0] = 1
    for k in range(len(t)):
        if t[k] >= next_restart - 1e-9:
            x = start_at(k)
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
