"""Nominal dynamics and the integrator (SPEC §4): hover, free fall, the sign and size of each
rotor's torque, invariants of the rigid body, RK4 convergence, batch = loop of singles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import rotations
from sim.dynamics import Model, rigid_body_derivative, step
from sim.state import LAGGED_DIM, POS, QUAT, RATE, RIGID_DIM, VEL, initial_state, world_velocity

DT = 0.02

# SPEC §2: where each motor sits (FRD, in units of l), named as the SPEC names them.
MOTOR_PLACE = {1: ("front", "right"), 2: ("rear", "left"), 3: ("front", "left"),
               4: ("rear", "right")}


def spec_torque(vehicle, thrusts):
    """τ of SPEC §4 for per-rotor thrusts T_i (κ = Q_i / T_i)."""
    t1, t2, t3, t4 = thrusts
    l = vehicle.arm_m
    kappa = vehicle.actuator.torque_per_thrust()
    return np.array([l * (-t1 + t2 + t3 - t4), l * (t1 - t2 + t3 - t4),
                     kappa * float(np.dot(vehicle.spin, thrusts))])


def fly(model, state, commands, dt=DT, substeps=1):
    """Step through a sequence of commands; returns all states [ticks + 1, N, dim]."""
    states = [state]
    for cmd in commands:
        state = step(model, state, cmd, dt, substeps=substeps)
        states.append(state)
    return np.array(states)


def attitude_error(qa, qb):
    """Angle of the rotation between two attitudes [rad]."""
    dq = rotations.multiply(rotations.conjugate(qa), qb)
    return 2.0 * np.arcsin(np.minimum(np.linalg.norm(dq[..., 1:], axis=-1), 1.0))


# --- hover and free fall -------------------------------------------------------------------

@pytest.mark.parametrize("n", [1, 6], ids=["single", "batch"])
def test_hover_at_the_hover_speed_stays_put(thesis, n):
    model = Model.from_vehicle(thesis)
    hover = math.sqrt(thesis.mass_kg * thesis.gravity_mps2 / (4 * thesis.actuator.thrust_coeff))
    start = initial_state(n, position=(0.3, -0.2, -5.0), euler=(0.0, 0.0, 0.7))
    state = start
    for _ in range(500):   # 10 s
        state = step(model, state, np.full((n, 4), hover), DT)
    np.testing.assert_allclose(state[:, POS], start[:, POS], rtol=0, atol=1e-9)
    np.testing.assert_allclose(state[:, VEL], 0.0, atol=1e-10)
    np.testing.assert_allclose(state[:, RATE], 0.0, atol=0)
    np.testing.assert_allclose(state[:, QUAT], start[:, QUAT], atol=1e-15)


@pytest.mark.parametrize("name", ["thesis", "crazyflie"])
def test_free_fall_at_minimum_command_follows_the_constant_acceleration_parabola(
        name, thesis, crazyflie):
    vehicle = {"thesis": thesis, "crazyflie": crazyflie}[name]
    model = Model.from_vehicle(vehicle)
    act = vehicle.actuator
    thrust = 4 * float(act.thrust(np.array(act.min)))
    accel = vehicle.gravity_mps2 - thrust / vehicle.mass_kg   # down, level, no torque
    assert accel > 0
    z0 = -100.0
    state = initial_state(position=(1.0, 2.0, z0))
    for k in range(1, 101):   # 2 s
        state = step(model, state, np.full((1, 4), act.min), DT)
        t = k * DT
        assert state[0, 2] == pytest.approx(z0 + 0.5 * accel * t * t, abs=1e-11)
        assert state[0, 5] == pytest.approx(accel * t, abs=1e-12)
    np.testing.assert_array_equal(state[0, :2], [1.0, 2.0])
    np.testing.assert_array_equal(state[0, QUAT], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(state[0, RATE], 0.0)


# --- one motor raised: the sign and the size of its torque -------------------------------

SPINS = {"spin +1 +1 -1 -1 (SPEC)": [1, 1, -1, -1], "spin -1 -1 +1 +1 (reversed)": [-1, -1, 1, 1]}


@pytest.mark.parametrize("spin", SPINS.values(), ids=SPINS.keys())
@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_one_raised_motor_rolls_pitches_and_yaws_the_documented_way(
        variant, accelerations, spin, motor):
    vehicle = variant(spin=spin)
    model = Model.from_vehicle(vehicle)
    cmd = np.full(4, vehicle.hover_command())
    cmd[motor - 1] += 60.0
    p_dot, q_dot, r_dot = accelerations(model, initial_state(position=(0, 0, -5))[0], cmd)[3:6]
    fore_aft, side = MOTOR_PLACE[motor]
    # A front motor raised lifts the nose (q̇ > 0), a rear one drops it.
    assert np.sign(q_dot) == (1 if fore_aft == "front" else -1)
    # A right motor raised lifts the right side: roll left (ṗ < 0).
    assert np.sign(p_dot) == (-1 if side == "right" else 1)
    # A counter-clockwise rotor (seen from above) raised yaws the body clockwise seen from
    # above, i.e. positive about NED's down-pointing z (ṙ > 0).
    assert np.sign(r_dot) == spin[motor - 1]


@pytest.mark.parametrize("spin", SPINS.values(), ids=SPINS.keys())
@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_one_raised_motor_turns_the_flying_vehicle_the_documented_way(variant, spin, motor):
    """The same signs in flight: the body rates and the roll and pitch angles after 0.2 s.

    (Not the Euler yaw: once rolled and pitched, ψ̇ = (q sin φ + r cos φ) / cos θ is led by
    the pitch rate, not by r.)"""
    vehicle = variant(spin=spin)
    model = Model.from_vehicle(vehicle)
    cmd = np.full((1, 4), vehicle.hover_command())
    cmd[0, motor - 1] += 60.0
    state = initial_state(position=(0, 0, -5))
    for _ in range(10):
        state = step(model, state, cmd, DT)
    roll, pitch, _ = rotations.to_euler(state[0, QUAT])
    p, q, r = state[0, RATE]
    fore_aft, side = MOTOR_PLACE[motor]
    assert np.sign(q) == np.sign(pitch) == (1 if fore_aft == "front" else -1)
    assert np.sign(p) == np.sign(roll) == (-1 if side == "right" else 1)
    assert np.sign(r) == spin[motor - 1]


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_one_raised_motor_gives_the_angular_acceleration_torque_over_inertia(
        thesis, variant, accelerations, motor):
    for vehicle in (thesis, variant(inertia_kgm2=[0.041, 0.067, 0.093], spin=[-1, -1, 1, 1])):
        model = Model.from_vehicle(vehicle)
        cmd = np.full(4, vehicle.hover_command())
        cmd[motor - 1] = 700.0
        thrusts = vehicle.actuator.thrust_coeff * cmd**2
        acc = accelerations(model, initial_state(position=(0, 0, -5))[0], cmd)
        expected = spec_torque(vehicle, thrusts) / np.array(vehicle.inertia_kgm2)
        np.testing.assert_allclose(acc[3:6], expected, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(acc[:3], [0.0, 0.0, -thrusts.sum() / vehicle.mass_kg],
                                   rtol=1e-14)


def test_the_derivative_is_the_newton_euler_equations_of_the_spec(variant):
    """SPEC §4 at a generic state: ṗ = R v_b, v̇_b = −ω×v_b + g Rᵀe_z + a, q̇ = ½ q⊗(0, ω),
    ω̇ = α − I⁻¹(ω × Iω), for given applied accelerations a, α."""
    vehicle = variant(inertia_kgm2=[0.041, 0.067, 0.093])
    model = Model.from_vehicle(vehicle)
    inertia = np.array(vehicle.inertia_kgm2)
    x = initial_state(position=(1.0, -2.0, -3.0), euler=(0.4, -0.3, 2.1),
                      velocity=(1.5, -0.7, 0.3), rates=(0.9, -1.3, 2.2))[0]
    applied = np.array([0.1, -0.2, -9.0, 0.5, -0.4, 0.3])
    dx = np.array(rigid_body_derivative(model, x.tolist(), applied.tolist()))
    rot = rotations.rotation_matrix(x[QUAT])
    v, w = x[VEL], x[RATE]
    np.testing.assert_allclose(dx[POS], rot @ v, rtol=1e-14)
    np.testing.assert_allclose(
        dx[VEL], -np.cross(w, v) + vehicle.gravity_mps2 * rot.T @ [0, 0, 1] + applied[:3],
        rtol=1e-13)
    np.testing.assert_allclose(dx[QUAT], 0.5 * rotations.multiply(x[QUAT], np.r_[0.0, w]),
                               rtol=1e-14)
    np.testing.assert_allclose(dx[RATE], applied[3:] - np.cross(w, inertia * w) / inertia,
                               rtol=1e-13)


# --- invariants ------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [1, 16], ids=["single", "batch"])
def test_the_quaternion_stays_a_unit_quaternion_over_a_long_tumbling_flight(thesis, n):
    model = Model.from_vehicle(thesis)
    rng = np.random.default_rng(7)
    state = initial_state(n, position=(0.0, 0.0, -1e5))
    ticks = 2000 if n == 1 else 500
    fastest, upside_down = 0.0, 0
    for k in range(ticks):
        if k % 5 == 0:   # a new random command over the full range every 0.1 s
            cmd = rng.uniform(100.0, 750.0, size=(n, 4))
        state = step(model, state, cmd, DT)
        norm = np.linalg.norm(state[:, QUAT], axis=-1)
        assert np.all(np.abs(norm - 1.0) <= 1e-12), (k, norm)
        fastest = max(fastest, float(np.abs(state[:, RATE]).max()))
        upside_down += int(np.any(np.abs(rotations.to_euler(state[:, QUAT])[:, 0]) > np.pi / 2))
    assert fastest > 10.0 and upside_down > ticks // 10   # it did tumble
    assert np.all(state[:, 2] < 0)   # and never touched the floor


INERTIAS = {
    "custom vehicle": ({"inertia_kgm2": [0.03, 0.05, 0.09]}, None),
    "inertia effect": ({}, {"inertia": {"ixx": 0.03, "iyy": 0.05, "izz": 0.09}}),
}


@pytest.mark.parametrize("overrides, effects", INERTIAS.values(), ids=INERTIAS.keys())
def test_torque_free_rotation_conserves_kinetic_energy_and_world_angular_momentum(
        variant, overrides, effects):
    vehicle = variant(effects=effects, **overrides)
    model = Model.from_vehicle(vehicle)
    inertia = np.array([0.03, 0.05, 0.09])
    assert model.inertia == tuple(inertia)
    # Four equal thrusts cancel every torque. Rates in all three axes, mostly about the
    # intermediate (unstable) axis, so that the body flips over and ω changes a lot.
    cmd = np.full((1, 4), vehicle.hover_command())
    state = initial_state(position=(0.0, 0.0, -1e4), rates=(0.3, 6.0, -0.4))

    def invariants(s):
        w = s[0, RATE]
        energy = 0.5 * w @ (inertia * w)
        momentum = rotations.rotation_matrix(s[0, QUAT]) @ (inertia * w)
        return energy, momentum

    e0, l0 = invariants(state)
    w0 = state[0, RATE].copy()
    for _ in range(150):   # 3 s
        state = step(model, state, cmd, DT, substeps=10)
        e, lw = invariants(state)
        assert abs(e - e0) <= 1e-6 * e0
        assert np.linalg.norm(lw - l0) <= 1e-6 * np.linalg.norm(l0)
    assert np.abs(state[0, RATE] - w0).max() > 3.0   # the body rates did change


# --- the integrator ---------------------------------------------------------------------------

def manoeuvre(vehicle, ticks=50):
    """Time-varying commands (one per 0.02 s tick) that roll, pitch, yaw and climb."""
    hover = vehicle.hover_command()
    roll_mix = np.array([-1.0, 1.0, 1.0, -1.0])
    pitch_mix = np.array([1.0, -1.0, 1.0, -1.0])
    yaw_mix = np.array(vehicle.spin, dtype=float)
    t = np.arange(ticks) * DT
    cmds = (hover + 15.0 * np.sin(2 * np.pi * 0.7 * t)[:, None]
            + 30.0 * np.sin(2 * np.pi * 0.9 * t + 0.3)[:, None] * roll_mix
            + 30.0 * np.sin(2 * np.pi * 1.1 * t + 1.0)[:, None] * pitch_mix
            + 100.0 * np.cos(2 * np.pi * 0.5 * t)[:, None] * yaw_mix)
    assert cmds.max() < vehicle.actuator.max and cmds.min() > vehicle.actuator.min
    return cmds[:, None, :]


def test_one_second_of_manoeuvring_at_the_default_step_agrees_with_a_ten_times_finer_step(
        thesis):
    model = Model.from_vehicle(thesis)
    start = initial_state(position=(0.0, 0.0, -2.0), velocity=(1.0, -0.5, 0.2))
    coarse = fly(model, start, manoeuvre(thesis), substeps=1)
    fine = fly(model, start, manoeuvre(thesis), substeps=10)
    angles = rotations.to_euler(fine[:, 0, QUAT])
    assert np.abs(angles[:, :2]).max() > 0.2 and np.abs(angles[:, 2]).max() > 0.1   # it manoeuvres
    assert np.linalg.norm(fine[-1, 0, POS] - start[0, POS]) > 0.3
    assert np.linalg.norm(coarse[:, 0, POS] - fine[:, 0, POS], axis=-1).max() <= 1e-4
    assert attitude_error(coarse[:, 0, QUAT], fine[:, 0, QUAT]).max() <= 1e-4


def test_halving_the_step_shrinks_the_error_about_sixteen_fold(thesis):
    model = Model.from_vehicle(thesis)
    start = initial_state(position=(0.0, 0.0, -2.0), velocity=(1.0, -0.5, 0.2))
    cmds = manoeuvre(thesis)
    ref = fly(model, start, cmds, substeps=32)[-1, 0]
    errors = []
    for substeps in (1, 2):
        end = fly(model, start, cmds, substeps=substeps)[-1, 0]
        errors.append((np.linalg.norm(end[POS] - ref[POS]), attitude_error(end[QUAT], ref[QUAT]),
                       np.linalg.norm(end[RATE] - ref[RATE])))
    (pos1, att1, rate1), (pos2, att2, rate2) = errors
    assert pos1 / pos2 > 8
    assert att1 / att2 > 8
    assert rate1 / rate2 > 8


# --- batches ----------------------------------------------------------------------------------

BATCH_EFFECTS = {
    "drag": {"d_xy": 0.3, "d_z": 0.5, "c_xy": 0.05, "c_z": 0.08},
    "motor_lag": {"tau_s": 0.04},
    "ground_effect": {"rotor_radius_m": 0.2},
}
OTHER_EFFECTS = {
    "thrust_gain": {"k": 0.95},
    "motor_imbalance": {"motor": 2, "k": 0.9},
    "com_offset": {"dx_m": 0.01, "dy_m": -0.02},
    "inertia": {"ixx": 0.06, "iyy": 0.05, "izz": 0.11},
    "external_force": {"fx_n": 1.0, "fy_n": -0.5, "fz_n": 0.3},
    "battery_sag": {"v_ref": 16.8},
}


def batch_start(model, n=7, seed=3):
    """n different states: some in the air, some near the floor (ground effect), one on it."""
    rng = np.random.default_rng(seed)
    state = np.zeros((n, model.dim))
    state[:, POS] = rng.uniform(-1.0, 1.0, (n, 3))
    state[:, 2] = np.linspace(-2.0, 0.0, n)   # the last one sits on the floor
    state[:, VEL] = rng.uniform(-1.0, 1.0, (n, 3))
    state[:, QUAT] = rotations.from_euler(*rng.uniform(-0.4, 0.4, (3, n)))
    state[:, RATE] = rng.uniform(-1.0, 1.0, (n, 3))
    state[-1, VEL] = state[-1, RATE] = 0.0
    if model.dim == LAGGED_DIM:
        state[:, 13:] = rng.uniform(300.0, 700.0, (n, 4))
    commands = rng.uniform(540.0, 680.0, (n, 4))   # around hover: most stay in the air
    commands[-1] = 100.0                           # the one on the floor stays there
    return state, commands


@pytest.mark.parametrize("effects", [{}, BATCH_EFFECTS, OTHER_EFFECTS],
                         ids=["nominal", "drag, motor lag, ground effect", "other effects"])
def test_a_batch_stepped_together_equals_each_vehicle_stepped_alone(variant, effects):
    model = Model.from_vehicle(variant(effects=effects))
    batch, commands = batch_start(model)
    n = len(batch)
    vbat = np.linspace(14.0, 16.8, n) if "battery_sag" in effects else None
    singles = [batch[i:i + 1] for i in range(n)]
    touched = np.zeros(n, dtype=bool)
    for k in range(40):
        cmd = commands * (1.0 + 0.1 * np.sin(0.3 * k + np.arange(n)))[:, None]
        batch = step(model, batch, cmd, DT, t=k * DT, substeps=2, vbat=vbat)
        singles = [step(model, s, cmd[i:i + 1], DT, t=k * DT, substeps=2,
                        vbat=None if vbat is None else vbat[i])
                   for i, s in enumerate(singles)]
        touched |= batch[:, 2] == 0.0
        np.testing.assert_allclose(batch, np.concatenate(singles), rtol=1e-12, atol=1e-12)
    assert touched.any() and not touched.all()   # the floor path ran, for some rows only


@pytest.mark.parametrize("n", [4097, 4099], ids=["last chunk of one", "last chunk of three"])
def test_a_batch_larger_than_one_chunk_equals_each_vehicle_stepped_alone(variant, n):
    """Big batches are stepped in chunks; every row, at the seams too, is still its own."""
    model = Model.from_vehicle(variant(effects={"battery_sag": {"v_ref": 16.8},
                                                "drag": {"d_xy": 0.2}}))
    rng = np.random.default_rng(n)
    state = initial_state(n, position=(0.0, 0.0, -3.0))
    state[:, VEL] = rng.uniform(-1.0, 1.0, (n, 3))
    state[:, RATE] = rng.uniform(-1.0, 1.0, (n, 3))
    commands = rng.uniform(450.0, 700.0, (n, 4))
    vbat = rng.uniform(14.0, 16.8, n)
    batch = state
    for k in range(3):
        batch = step(model, batch, commands, DT, t=k * DT, vbat=vbat)
    for i in (0, 4095, 4096, n - 1):
        single = state[i:i + 1]
        for k in range(3):
            single = step(model, single, commands[i:i + 1], DT, t=k * DT, vbat=vbat[i])
        np.testing.assert_allclose(batch[i:i + 1], single, rtol=1e-12, atol=1e-12)


def test_a_batch_of_identical_vehicles_stays_identical(thesis):
    model = Model.from_vehicle(thesis)
    state = initial_state(5, position=(0, 0, -3), rates=(0.3, -0.2, 0.1))
    for cmd in manoeuvre(thesis, ticks=20):
        state = step(model, state, np.repeat(cmd, 5, axis=0), DT)
    np.testing.assert_array_equal(state, np.repeat(state[:1], 5, axis=0))


# --- the step function's contract ---------------------------------------------------------------

@pytest.mark.parametrize("n, order", [(1, "C"), (3, "C"), (3, "F")],
                         ids=["single", "batch", "batch, Fortran order"])
def test_step_does_not_modify_its_inputs_and_keeps_no_state(thesis, n, order):
    model = Model.from_vehicle(thesis)
    state = initial_state(n, position=(0, 0, -1), velocity=(1, 0, 0), rates=(0.1, 0.2, 0.3))
    state = np.asarray(state, order=order)   # F order: state.T is a view, not a copy
    cmd = np.full((n, 4), 650.0)
    state_copy, cmd_copy = state.copy(), cmd.copy()
    first = step(model, state, cmd, DT, substeps=2)
    second = step(model, state, cmd, DT, substeps=2)
    np.testing.assert_array_equal(state, state_copy)
    np.testing.assert_array_equal(cmd, cmd_copy)
    np.testing.assert_array_equal(first, second)
    assert first.shape == (n, RIGID_DIM)


@pytest.mark.parametrize("n", [1, 3], ids=["single", "batch"])
def test_commands_outside_the_actuator_range_act_as_the_nearest_limit(thesis, n):
    model = Model.from_vehicle(thesis)
    state = initial_state(n, position=(0, 0, -1))
    wild = np.tile([1000.0, 20.0, 750.0, -5.0], (n, 1))
    clipped = np.tile([750.0, 100.0, 750.0, 100.0], (n, 1))
    np.testing.assert_array_equal(step(model, state, wild, DT), step(model, state, clipped, DT))


def test_step_rejects_a_state_of_the_wrong_shape(thesis, variant):
    with pytest.raises(ValueError, match="shape"):
        step(Model.from_vehicle(thesis), np.zeros(RIGID_DIM), np.zeros((1, 4)), DT)
    lagged = Model.from_vehicle(variant(effects={"motor_lag": {"tau_s": 0.05}}))
    with pytest.raises(ValueError, match="17"):
        step(lagged, initial_state(), np.zeros((1, 4)), DT)


def test_step_rejects_a_command_that_does_not_match_the_batch(thesis):
    model = Model.from_vehicle(thesis)
    hover = thesis.hover_command()
    with pytest.raises(ValueError, match="command must have shape"):
        step(model, initial_state(1), np.full(4, hover), DT)
    with pytest.raises(ValueError, match=r"\[3, 4\]"):
        step(model, initial_state(3), np.full((1, 4), hover), DT)


def test_the_world_velocity_is_the_body_velocity_rotated_into_ned():
    state = initial_state(2, euler=(0.0, 0.0, np.pi / 2), velocity=(2.0, 0.0, 1.0))
    np.testing.assert_allclose(world_velocity(state), [[0.0, 2.0, 1.0]] * 2, atol=1e-15)
