"""Force and torque residuals: what the measured motion needs minus what the model gives.

Accelerations come from the measured pose by centred local fits (`smoothing`): world
acceleration from positions, angular acceleration from the attitude relative to each
centre sample. The model's accelerations (the simulator's own `applied_accelerations`,
so every effect is computed exactly as the simulator does) are evaluated at the
smoothed state in the middle of each tick, with that tick's held command, and passed
through the same estimator kernel. Measured minus predicted, per tick: [world
acceleration (3), body angular acceleration (3)]. Ticks near the floor, or without
enough samples around them, are not usable (`Kinematics.usable`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from discrepancy.smoothing import LocalFit, local_fit
from discrepancy.tracks import Track
from sim import rotations
from sim.dynamics import Model, applied_accelerations, delay_split, rigid_body_derivative
from sim.effects import MocapMisalignment
from sim.state import MOTOR, POS, QUAT, RATE, VEL


@dataclass(frozen=True)
class SmoothingConfig:
    """How poses are differentiated, and in what units residuals are weighed."""

    half_width_s: float = 0.14
    """Half the span of each centred fit (±7 ticks at 50 Hz)."""
    degree: int = 3
    position_sigma_m: float = 0.5e-3
    """Scale of position noise: residuals are counted in these units (motion capture)."""
    attitude_sigma_rad: float = math.radians(0.2)


@dataclass
class Kinematics:
    """Smoothed motion of one track, per tick, and at the middle of each tick."""

    fit: LocalFit
    acc_world: np.ndarray
    """[G, 3] measured world acceleration (smoothed second derivative)."""
    ang_acc: np.ndarray
    """[G, 3] measured body angular acceleration."""
    tick_state: np.ndarray
    """[G, 13] smoothed rigid-body state at tick k (sim.state layout)."""
    mid_state: np.ndarray
    """[G, 13] the same half a tick later, where tick k's command acts."""
    usable: np.ndarray
    """[G] the estimate at tick k uses only flight samples and enough of them."""
    sigma: np.ndarray
    """[G, 6] noise of each residual component, for weighting."""


def _relative_rotations(fit: LocalFit, quat: np.ndarray) -> np.ndarray:
    """[G, 2h+1, 3] small rotation vectors of each neighbour relative to the centre sample."""
    near = fit.neighbours(np.nan_to_num(quat))
    centre = np.nan_to_num(quat)[:, None, :]
    turn = rotations.multiply(rotations.conjugate(centre), near)
    vec = 2.0 * turn[..., 1:] * np.where(turn[..., :1] < 0, -1.0, 1.0)
    return vec


def kinematics(track: Track, config: SmoothingConfig = SmoothingConfig()) -> Kinematics:
    h = max(2, round(config.half_width_s / track.dt))
    fit = local_fit(track.measured, track.dt, h, config.degree)
    pos = fit.apply(track.position, 0)
    vel = fit.apply(track.position, 1)
    acc = fit.apply(track.position, 2)
    # At a lost centre sample there is no reference attitude: use the last measured one.
    ref_idx = np.where(track.measured, np.arange(track.ticks), -1)
    ref_idx = np.maximum.accumulate(ref_idx)
    ref_idx = np.where(ref_idx < 0, np.argmax(track.measured), ref_idx)
    ref = track.quaternion[ref_idx]
    rel = _relative_rotations(fit, _fill(track.quaternion, ref))
    weights = fit.weights
    r0 = np.einsum("gj,gjc->gc", weights[:, 0], rel)
    rates = np.einsum("gj,gjc->gc", weights[:, 1], rel)
    ang_acc = np.einsum("gj,gjc->gc", weights[:, 2], rel)
    quat = rotations.normalize(rotations.multiply(
        ref, np.concatenate([np.ones((track.ticks, 1)), 0.5 * r0], axis=1)))
    state = np.zeros((track.ticks, 13))
    state[:, POS], state[:, QUAT], state[:, RATE] = pos, quat, rates
    state[:, VEL] = np.einsum("gji,gj->gi", rotations.rotation_matrix(quat), vel)
    nxt = np.minimum(np.arange(track.ticks) + 1, track.ticks - 1)
    mid = state.copy()
    mid[:, POS] = 0.5 * (pos + pos[nxt])
    q_next = quat[nxt] * np.sign(np.einsum("ij,ij->i", quat[nxt], quat))[:, None]
    mid[:, QUAT] = rotations.normalize(quat + q_next)
    mid[:, RATE] = 0.5 * (rates + rates[nxt])
    v_mid = 0.5 * (vel + vel[nxt])
    mid[:, VEL] = np.einsum("gji,gj->gi", rotations.rotation_matrix(mid[:, QUAT]), v_mid)
    floor = track.measured & ~track.airborne
    near_floor = fit.neighbours(floor.astype(float)).sum(axis=1) > 0
    usable = fit.valid & ~near_floor & fit.valid[nxt]
    noise = np.sqrt((weights[:, 2] ** 2).sum(axis=1))
    sigma = np.concatenate([np.repeat((config.position_sigma_m * noise)[:, None], 3, axis=1),
                            np.repeat((config.attitude_sigma_rad * noise)[:, None], 3, axis=1)], axis=1)
    sigma = np.where(sigma > 0, sigma, 1.0)
    return Kinematics(fit, acc, ang_acc, state, mid, usable, sigma)


def _fill(quat: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Missing attitudes replaced by the reference (they carry zero weight in the fits)."""
    return np.where(np.isnan(quat), ref, quat)


def effective_commands(model: Model, track: Track) -> np.ndarray:
    """[G, 4] the command the motors act on over each tick: the held one, or with `motor_delay`
    the mean of the two delayed commands the tick sees (`sim.dynamics.delay_split`), weighted
    by how long each acts (before the log's first row: its first command)."""
    cmd = np.clip(track.command, model.cmd_min, model.cmd_max)
    fx = model.vehicle.effects.motor_delay
    if fx is None:
        return cmd
    d = float(fx.delay_s)
    m, f = delay_split(d, track.dt, math.floor(d / track.dt) + 2)
    ticks = np.arange(track.ticks)
    before, after = cmd[np.maximum(ticks - m - 1, 0)], cmd[np.maximum(ticks - m, 0)]
    w = float(f) / track.dt
    return w * before + (1.0 - w) * after


def measured_to_true(misalignment: MocapMisalignment, state: np.ndarray) -> np.ndarray:
    """A [N, 13] state from the measured body frame to the vehicle's: q_m undone on the attitude,
    body velocity and rates turned by R_m (v_true = R_m v_measured), the angles scalars or [N]."""
    r_m = rotations.rotation_matrix(misalignment.quaternion())
    out = np.array(state, dtype=float, copy=True)
    out[:, QUAT] = misalignment.true(state[:, QUAT])
    out[:, VEL] = np.einsum("...ij,...j->...i", r_m, state[:, VEL])
    out[:, RATE] = np.einsum("...ij,...j->...i", r_m, state[:, RATE])
    return out


def lagged_commands(track: Track, model: Model, tau_s: float) -> np.ndarray:
    """[G, 4] rotor state in the middle of each tick under a first-order lag of τ.

    The exact response to the held (or delayed, `effective_commands`) commands, started at
    the actuator minimum where the log begins on the floor (motors idle), else at the first
    command.
    """
    cmd = effective_commands(model, track)
    half = math.exp(-0.5 * track.dt / tau_s)
    start = np.full(4, model.cmd_min) if not track.airborne[0] else cmd[0].copy()
    omega = first_order_response(cmd, start, math.exp(-track.dt / tau_s))
    return cmd + (omega - cmd) * half


def first_order_response(cmd: np.ndarray, start: np.ndarray, decay: float, block: int = 64) -> np.ndarray:
    """[G, C] state at the start of each tick of ω_{k+1} = a ω_k + (1 − a) c_k (a = `decay`), ω_0 = start.

    Exact, in blocks of `block` ticks: inside a block
    ω_{k0+i} = aⁱ ω_{k0} + (1 − a) Σ_{j<i} a^{i−1−j} c_{k0+j}, one small matrix product per
    block instead of one Python step per tick (the powers stay ≤ 1: no growth, no overflow).
    """
    i = np.arange(block + 1)[:, None]
    power = i - 1 - np.arange(block)[None, :]
    lower = np.where(power >= 0, decay ** np.maximum(power, 0), 0.0) * (1.0 - decay)   # [B+1, B]
    carry = decay ** np.arange(block + 1, dtype=float)
    out = np.empty_like(cmd, dtype=float)
    omega = np.asarray(start, dtype=float)
    for k0 in range(0, len(cmd), block):
        c = cmd[k0:k0 + block]
        m = len(c)
        states = carry[:m + 1, None] * omega + lower[:m + 1, :m] @ c
        out[k0:k0 + m], omega = states[:m], states[m]
    return out


def predicted_accelerations(model: Model, track: Track, kin: Kinematics,
                            motor_state: np.ndarray | None = None) -> np.ndarray:
    """[G, 6] the model's world and angular accelerations per tick, smoothed like the measurement."""
    state = kin.mid_state
    misaligned = model.vehicle.effects.mocap_misalignment
    if misaligned is not None:
        state = measured_to_true(misaligned, state)
    if model.vehicle.effects.motor_lag is not None:
        state = np.concatenate([state, motor_state], axis=1)
    rows = list(np.ascontiguousarray(state.T))
    cmd = effective_commands(model, track)
    cmd_rows = list(np.ascontiguousarray(cmd.T))
    t_mid = track.time_s + 0.5 * track.dt
    acc = applied_accelerations(model, rows, cmd_rows, t_mid, track.vbat)
    deriv = rigid_body_derivative(model, rows, acc)
    rot = rotations.rotation_matrix(state[:, QUAT])
    force = np.stack([np.broadcast_to(a, (track.ticks,)) for a in acc[:3]], axis=1)
    world = np.einsum("gij,gj->gi", rot, force)
    world[:, 2] += model.vehicle.gravity_mps2
    angular = np.stack([np.broadcast_to(d, (track.ticks,)) for d in deriv[10:13]], axis=1)
    if misaligned is not None:   # measured in the measured body frame: R_mᵀ ω̇
        r_m = rotations.rotation_matrix(misaligned.quaternion())
        angular = np.einsum("...ji,...j->...i", r_m, angular)
    return kin.fit.smooth_ticks(np.concatenate([world, angular], axis=1))


def measured_accelerations(kin: Kinematics) -> np.ndarray:
    return np.concatenate([kin.acc_world, kin.ang_acc], axis=1)


def equation_residuals(model: Model, track: Track, kin: Kinematics,
                       motor_state: np.ndarray | None = None) -> np.ndarray:
    """[G, 6] measured minus predicted accelerations (zero where not usable)."""
    if model.vehicle.effects.motor_lag is not None and motor_state is None:
        motor_state = lagged_commands(track, model, float(model.vehicle.effects.motor_lag.tau_s))
    res = measured_accelerations(kin) - predicted_accelerations(model, track, kin, motor_state)
    return np.where(kin.usable[:, None], res, 0.0)


__all__ = ["MOTOR", "Kinematics", "SmoothingConfig", "effective_commands", "equation_residuals",
           "first_order_response", "kinematics",
           "lagged_commands", "measured_to_true", "measured_accelerations", "predicted_accelerations"]
