"""Newton-Euler quadcopter dynamics (SPEC §4) with the effects of SPEC §5.

`step(model, state, command, dt)` is the one entry point: pure, batched over the
leading axis, RK4 with the command held over the step (zero-order hold), optional
sub-steps, floor contact after each sub-step.

With `motor_delay` the state carries the commands of the last ticks (`Model.history`,
newest first), so a delayed command is still a pure function of state and input: over
a step the motors see the command issued d earlier, which changes once inside the step,
at the fraction f = d − m·dt (m = ⌊d/dt⌋); the step is integrated in those two pieces,
each with its command held.

Speed: the physics is written once, over *component rows* — a list with one entry
per state variable. A batch passes contiguous numpy rows [N] (few, long array
operations); a single vehicle passes plain Python floats, because at batch size one
numpy's per-call overhead (~0.5 µs) would cost ten times the arithmetic itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.effects import Effects
from sim.rotations import rotation_entries, yaw_only
from sim.state import LAGGED_DIM, MOTOR, QUAT, RATE, RIGID_DIM, VEL
from sim.vehicle import Vehicle

# Rotor positions in FRD per motor (SPEC §2), in units of the arm length l.
ROTOR_X = (1.0, -1.0, 1.0, -1.0)
ROTOR_Y = (1.0, -1.0, -1.0, 1.0)

_CHUNK = 4096
"""Largest batch stepped at once; bigger ones go in chunks (measured fastest here)."""

# Effects whose forces change within a step, so they are re-evaluated at each RK4 stage.
_STAGE_EFFECTS = ("drag", "motor_lag", "ground_effect", "com_offset", "external_force", "battery_sag")


@dataclass(frozen=True, eq=False)
class Model:
    """A vehicle compiled for simulation: its constants as plain floats, no state.

    For a batch of more than one, any float constant may instead be an array [N], one
    value per vehicle: the arithmetic is over rows, so N different vehicles step at once
    (training's domain randomisation does this, `training.randomisation.ModelBank`).
    """

    vehicle: Vehicle
    dim: int
    """State length: 13, or 17 with motor lag."""
    inertia: tuple[float, float, float]
    """True diagonal inertia (nominal, or the `inertia` effect's)."""
    cmd_min: float
    cmd_max: float
    rotor_scale: tuple[float, float, float, float]
    """Constant per-rotor thrust and torque factor (thrust_gain × motor_imbalance)."""
    roll_per_thrust: tuple[float, float, float, float]
    """ṗ per newton of each rotor's thrust: −y_i / Ixx."""
    pitch_per_thrust: tuple[float, float, float, float]
    """q̇ per newton of each rotor's thrust: x_i / Iyy."""
    yaw_per_thrust: tuple[float, float, float, float]
    """ṙ per newton of each rotor's thrust: spin_i κ / Izz, κ the torque per thrust."""
    gyro: tuple[float, float, float]
    """Coefficients of −I⁻¹(ω × Iω): ((Iy−Iz)/Ix, (Iz−Ix)/Iy, (Ix−Iy)/Iz)."""
    stage_dependent: bool
    """Whether the applied forces change within a step (effects), or stay held."""
    bias_acc: tuple[float, float, float] | None = None
    """Angular acceleration of the `torque_bias` effect: (tx/Ixx, ty/Iyy, tz/Izz) [rad/s²]."""
    period_s: float | None = None
    """Control period the model steps at; needed (and enforced) only with `motor_delay`."""
    delay_slots: int = 0
    """Commands kept in the state for `motor_delay`: ⌈d/period⌉ (the largest d of a batch)."""

    @property
    def history(self) -> slice:
        """The command-history columns of the state: slot j [4] is the command of j+1 ticks ago."""
        start = self.dim - 4 * self.delay_slots
        return slice(start, self.dim)

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle, period_s: float | None = None) -> Model:
        """Compile `vehicle`; `period_s` is the step's dt, which a `motor_delay` needs."""
        fx: Effects = vehicle.effects
        inertia = list(vehicle.inertia_kgm2)
        if fx.inertia is not None:
            for axis, true in enumerate((fx.inertia.ixx, fx.inertia.iyy, fx.inertia.izz)):
                inertia[axis] = inertia[axis] if true is None else true
        ixx, iyy, izz = inertia
        scale = [1.0] * 4
        if fx.thrust_gain is not None:
            scale = [s * fx.thrust_gain.k for s in scale]
        if fx.motor_imbalance is not None:
            scale[fx.motor_imbalance.motor - 1] *= fx.motor_imbalance.k
        if fx.motor_gains is not None:
            scale = [s * k for s, k in zip(scale, fx.motor_gains.k)]
        bias = None
        if fx.torque_bias is not None:
            b = fx.torque_bias
            bias = (b.tx_nm / ixx, b.ty_nm / iyy, b.tz_nm / izz)
        slots = 0
        if fx.motor_delay is not None and period_s is not None:
            if not (math.isfinite(period_s) and period_s > 0):
                raise ValueError(f"period_s = {period_s!r}: must be a positive number of seconds")
            longest = float(np.max(fx.motor_delay.delay_s))
            slots = max(1, math.ceil(longest / period_s - 1e-9))
        arm = vehicle.arm_m
        kappa = vehicle.actuator.torque_per_thrust()
        return cls(
            vehicle=vehicle,
            dim=(LAGGED_DIM if fx.motor_lag is not None else RIGID_DIM) + 4 * slots,
            inertia=(ixx, iyy, izz),
            cmd_min=float(vehicle.actuator.min),
            cmd_max=float(vehicle.actuator.max),
            rotor_scale=tuple(scale),
            roll_per_thrust=tuple(-arm * y / ixx for y in ROTOR_Y),
            pitch_per_thrust=tuple(arm * x / iyy for x in ROTOR_X),
            yaw_per_thrust=tuple(kappa * s / izz for s in vehicle.spin),
            gyro=((iyy - izz) / ixx, (izz - ixx) / iyy, (ixx - iyy) / izz),
            stage_dependent=any(getattr(fx, name) is not None for name in _STAGE_EFFECTS),
            bias_acc=bias,
            period_s=None if period_s is None else float(period_s),
            delay_slots=slots,
        )


def full_state(model: Model, rigid: np.ndarray, command=None) -> np.ndarray:
    """A [N, model.dim] state from a rigid-body one [N, 13]: the motor-lag states and every
    command-history slot at `command` (one value, four, or [N, 4]; default the actuator
    minimum: motors idle), as if that command had been held for long."""
    rigid = np.asarray(rigid, dtype=float)
    command = model.cmd_min if command is None else command
    state = np.zeros((rigid.shape[0], model.dim))
    state[:, :RIGID_DIM] = rigid[:, :RIGID_DIM]
    if model.vehicle.effects.motor_lag is not None:
        state[:, MOTOR] = command
    if model.delay_slots:
        hist = np.broadcast_to(np.asarray(command, dtype=float), (rigid.shape[0], 4))
        state[:, model.history] = np.tile(hist, (1, model.delay_slots))
    return state


def rigid_body_derivative(model: Model, x: list, acc: list) -> list:
    """ẋ of SPEC §4 over component rows, given the applied accelerations.

    acc = [specific force u̇, v̇, ẇ from rotors and effects, angular acceleration ṗ, q̇, ṙ
    from torques, then motor-state derivatives if any].
    """
    u, v, w, qw, qx, qy, qz, p, q, r = x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_entries(qw, qx, qy, qz)
    g = model.vehicle.gravity_mps2
    kx, ky, kz = model.gyro
    derivative = [
        r00 * u + r01 * v + r02 * w,
        r10 * u + r11 * v + r12 * w,
        r20 * u + r21 * v + r22 * w,
        r * v - q * w + g * r20 + acc[0],
        p * w - r * u + g * r21 + acc[1],
        q * u - p * v + g * r22 + acc[2],
        -0.5 * (qx * p + qy * q + qz * r),
        0.5 * (qw * p + qy * r - qz * q),
        0.5 * (qw * q + qz * p - qx * r),
        0.5 * (qw * r + qx * q - qy * p),
        kx * q * r + acc[3],
        ky * p * r + acc[4],
        kz * p * q + acc[5],
    ]
    if len(acc) > 6:
        derivative += acc[6:]
    return derivative


def rotor_thrusts(model: Model, x: list, cmd: list, t: float, vbat) -> tuple[list, list]:
    """Per-rotor thrust, and the thrust whose reaction torque yaws the vehicle.

    The two differ only near the ground, where ground effect raises thrust, not torque.
    """
    fx = model.vehicle.effects
    actual = x[MOTOR] if fx.motor_lag is not None else cmd
    thrust_of = model.vehicle.actuator.thrust
    thrust = [thrust_of(m) * s for m, s in zip(actual, model.rotor_scale)]
    if fx.battery_sag is not None:
        if fx.battery_sag.s_per_s is not None:
            sag = 1.0 - fx.battery_sag.s_per_s * t
        elif vbat is None:
            raise ValueError("battery_sag with v_ref needs the battery voltage: step(..., vbat=...)")
        else:
            sag = (vbat / fx.battery_sag.v_ref) ** 2
        thrust = [f * sag for f in thrust]
    if fx.ground_effect is None:
        return thrust, thrust
    radius = fx.ground_effect.rotor_radius_m
    qw, qx, qy, qz = x[QUAT]
    r20, r21 = 2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx)   # world z of body x and y
    arm = model.vehicle.arm_m
    lift = []
    for f, rx, ry in zip(thrust, ROTOR_X, ROTOR_Y):
        height = np.maximum(-(x[2] + arm * (rx * r20 + ry * r21)), radius / 2)
        lift.append(f / (1.0 - (radius / (4.0 * height)) ** 2))
    return lift, thrust


def applied_accelerations(model: Model, x: list, cmd: list, t: float, vbat) -> list:
    """Rotor forces and torques, the effects, and the motor-lag derivatives, as ẋ terms."""
    fx = model.vehicle.effects
    lift, reaction = rotor_thrusts(model, x, cmd, t, vbat)
    mass = model.vehicle.mass_kg
    total = lift[0] + lift[1] + lift[2] + lift[3]
    force = [0.0, 0.0, -total]
    if fx.drag is not None:
        d = fx.drag
        for axis, (lin, quad) in enumerate(((d.d_xy, d.c_xy), (d.d_xy, d.c_xy), (d.d_z, d.c_z))):
            vel = x[VEL.start + axis]
            force[axis] = force[axis] - lin * vel - quad * abs(vel) * vel
    if fx.external_force is not None:
        e = fx.external_force
        rot = rotation_entries(*x[QUAT])
        for axis in range(3):   # body force = Rᵀ f_world
            force[axis] = force[axis] + rot[axis] * e.fx_n + rot[3 + axis] * e.fy_n + rot[6 + axis] * e.fz_n
    acc = [f / mass for f in force]
    for coeffs, of in ((model.roll_per_thrust, lift), (model.pitch_per_thrust, lift),
                       (model.yaw_per_thrust, reaction)):
        acc.append(coeffs[0] * of[0] + coeffs[1] * of[1] + coeffs[2] * of[2] + coeffs[3] * of[3])
    if fx.com_offset is not None:
        ixx, iyy, _ = model.inertia
        acc[3] = acc[3] + fx.com_offset.dy_m * total / ixx
        acc[4] = acc[4] - fx.com_offset.dx_m * total / iyy
    if model.bias_acc is not None:
        acc[3:6] = [a + b for a, b in zip(acc[3:6], model.bias_acc)]
    if fx.motor_lag is not None:
        tau = fx.motor_lag.tau_s
        acc += [(c - o) / tau for c, o in zip(cmd, x[MOTOR])]
    return acc


def _axpy(x: list, k: list, h: float) -> list:
    """x + h·k, row by row."""
    return [a + h * b for a, b in zip(x, k)]


def _rk4(model: Model, x, cmd, h: float, t: float, vbat):
    """One RK4 step over component rows, the quaternion renormalised after it (the applied
    accelerations once for the step when no effect changes them within it)."""
    half = 0.5 * h
    if model.stage_dependent:
        k1 = rigid_body_derivative(model, x, applied_accelerations(model, x, cmd, t, vbat))
        x2 = _axpy(x, k1, half)
        k2 = rigid_body_derivative(model, x2, applied_accelerations(model, x2, cmd, t + half, vbat))
        x3 = _axpy(x, k2, half)
        k3 = rigid_body_derivative(model, x3, applied_accelerations(model, x3, cmd, t + half, vbat))
        x4 = _axpy(x, k3, h)
        k4 = rigid_body_derivative(model, x4, applied_accelerations(model, x4, cmd, t + h, vbat))
    else:
        held = applied_accelerations(model, x, cmd, t, vbat)
        k1 = rigid_body_derivative(model, x, held)
        k2 = rigid_body_derivative(model, _axpy(x, k1, half), held)
        k3 = rigid_body_derivative(model, _axpy(x, k2, half), held)
        k4 = rigid_body_derivative(model, _axpy(x, k3, h), held)
    sixth = h / 6.0
    x = [a + sixth * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    inv = (qw * qw + qx * qx + qy * qy + qz * qz) ** -0.5
    x[6], x[7], x[8], x[9] = qw * inv, qx * inv, qy * inv, qz * inv
    return x


def floor_contact(state: np.ndarray) -> np.ndarray:
    """The floor z = 0 carries the vehicle: no penetration, no bounce, no sliding.

    A vehicle that ends a sub-step below the floor is put back on it, level (on its legs)
    with its heading kept, at rest; one whose thrust exceeds its weight leaves it freely.
    Modifies and returns `state` [N, dim].
    """
    below = state[:, 2] > 0.0
    if below.any():
        state[below, 2] = 0.0
        state[below, VEL] = 0.0
        state[below, RATE] = 0.0
        state[below, QUAT] = yaw_only(state[below, QUAT])
    return state


def step(model: Model, state: np.ndarray, command: np.ndarray, dt: float, *,
         t: float | np.ndarray = 0.0, substeps: int = 1,
         vbat: np.ndarray | float | None = None) -> np.ndarray:
    """Advance a batch of vehicles by dt with the commands held (zero-order hold).

    state:   [N, model.dim] (layout in sim.state); one vehicle is a batch of one.
    command: [N, 4] in the actuator's unit, clipped to its range.
    t:       time since the start of the flight [s], scalar or [N] (battery sag).
    vbat:    battery voltage [N] or scalar [V] (battery sag with `v_ref`).
    Returns a new state array; the input is not modified.
    """
    state = np.asarray(state, dtype=float)
    if state.ndim != 2 or state.shape[1] != model.dim:
        raise ValueError(f"state must have shape [N, {model.dim}], got {state.shape}")
    cmd = np.clip(command, model.cmd_min, model.cmd_max)
    if cmd.shape != (state.shape[0], 4):
        raise ValueError(f"command must have shape [{state.shape[0]}, 4] like the state's batch, "
                         f"got {cmd.shape}")
    if state.shape[0] > _CHUNK:   # keep the temporaries in cache
        return np.concatenate([
            step(model, state[i:i + _CHUNK], cmd[i:i + _CHUNK], dt,
                 t=t if np.ndim(t) == 0 else t[i:i + _CHUNK], substeps=substeps,
                 vbat=vbat if np.ndim(vbat) == 0 else vbat[i:i + _CHUNK])
            for i in range(0, state.shape[0], _CHUNK)])
    if model.vehicle.effects.motor_delay is not None:
        return _step_delayed(model, state, cmd, dt, t, substeps, vbat)
    single = state.shape[0] == 1
    if single:
        x, cmd_rows = state[0].tolist(), cmd[0].tolist()
        vbat = None if vbat is None else float(np.ravel(vbat)[0])
        t = t if isinstance(t, float) else float(np.ravel(t)[0])
    else:
        t = t if np.ndim(t) == 0 else np.asarray(t, dtype=float)
        x, cmd_rows = list(np.ascontiguousarray(state.T)), list(np.ascontiguousarray(cmd.T))
    x = _integrate(model, x, cmd_rows, dt, t, substeps, vbat, single)
    return np.array([x]) if single else np.stack(x, axis=1)


def step_one(model: Model, x: list[float], command, dt: float, *, t: float = 0.0, substeps: int = 1,
             vbat: float | None = None) -> list[float]:
    """`step` for one vehicle on plain floats, without numpy's per-call cost: x a list of
    model.dim floats, command four floats (clipped to the actuator's range), the same RK4 and
    floor contact. Returns a new list. Not for `motor_delay`, whose command history lives in
    the batched state (`step` keeps it)."""
    if model.vehicle.effects.motor_delay is not None:
        raise ValueError("step_one has no command history for motor_delay: use step")
    lo, hi = model.cmd_min, model.cmd_max
    cmd = [lo if c < lo else (hi if c > hi else float(c)) for c in command]
    return _integrate(model, x, cmd, dt, t, substeps, vbat, True)


def _integrate(model: Model, x, cmd_rows, duration, t, substeps: int, vbat, single: bool):
    """`substeps` RK4 steps over `duration` (a float, or [N] per row) with the command held."""
    h = duration / substeps
    for i in range(substeps):
        x = _rk4(model, x, cmd_rows, h, t + i * h, vbat)
        if (x[2] > 0.0) if single else (x[2] > 0.0).any():
            x = floor_contact(np.array([x]) if single else np.stack(x, axis=1))
            x = x[0].tolist() if single else list(np.ascontiguousarray(x.T))
    return x


def delay_split(delay_s, dt: float, slots: int):
    """(m, f): the motors see the command of m+1 ticks ago for the first f seconds of a
    step, then that of m ticks ago (m = 0: the new one); m = ⌊d/dt⌋, f = d − m dt."""
    m = np.clip(np.floor(np.asarray(delay_s, dtype=float) / dt), 0, slots - 1).astype(int)
    f = np.clip(delay_s - m * dt, 0.0, dt)
    return m, f


def _step_delayed(model: Model, state: np.ndarray, cmd: np.ndarray, dt: float, t, substeps: int, vbat):
    """`step` with `motor_delay`: the delayed command in two held pieces, the history shifted."""
    if model.period_s is None:
        raise ValueError("motor_delay keeps the last commands in the state: build the model with "
                         "Model.from_vehicle(vehicle, period_s=dt)")
    if abs(dt - model.period_s) > 1e-9 * model.period_s:
        raise ValueError(f"the model keeps one command per {model.period_s:g} s tick (motor_delay); "
                         f"it cannot step by dt = {dt!r}")
    n, slots = state.shape[0], model.delay_slots
    hist = state[:, model.history].reshape(n, slots, 4)
    issued = np.concatenate([cmd[:, None, :], hist], axis=1)          # [N, slots + 1, 4], newest first
    m, f = delay_split(model.vehicle.effects.motor_delay.delay_s, dt, slots)
    rows = np.arange(n)
    before, after = issued[rows, m + 1], issued[rows, m]
    dynamic = state[:, :model.history.start]
    single = n == 1
    if single:
        x = dynamic[0].tolist()
        vbat = None if vbat is None else float(np.ravel(vbat)[0])
        t = t if isinstance(t, float) else float(np.ravel(t)[0])
        f = float(np.ravel(f)[0])
        pieces = [(before[0].tolist(), f, t), (after[0].tolist(), dt - f, t + f)]
    else:
        t = t if np.ndim(t) == 0 else np.asarray(t, dtype=float)
        x = list(np.ascontiguousarray(dynamic.T))
        f = f if np.ndim(f) == 0 else np.asarray(f, dtype=float)
        pieces = [(list(np.ascontiguousarray(before.T)), f, t),
                  (list(np.ascontiguousarray(after.T)), dt - f, t + f)]
    for cmd_rows, duration, start in pieces:
        if np.any(duration > 0.0):
            x = _integrate(model, x, cmd_rows, duration, start, substeps, vbat, single)
    x = np.array([x]) if single else np.stack(x, axis=1)
    return np.concatenate([x, issued[:, :slots].reshape(n, 4 * slots)], axis=1)
