"""Each model extension of SPEC §5 moves the dynamics in its documented direction by its
documented amount: the applied accelerations with the effect against those without, and
against the SPEC formula computed here by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import rotations
from sim.dynamics import Model, step
from sim.state import LAGGED_DIM, MOTOR, QUAT, RATE, RIGID_DIM, VEL, initial_state, world_velocity

DT = 0.02
RX = np.array([1.0, -1.0, 1.0, -1.0])   # rotor x / l, SPEC §2
RY = np.array([1.0, -1.0, -1.0, 1.0])   # rotor y / l
UNEQUAL = np.array([560.0, 610.0, 640.0, 590.0])   # a command that rolls, pitches and yaws


def spec_torque(vehicle, thrusts, torque_thrusts=None):
    """τ of SPEC §4; the yaw row from `torque_thrusts` where those differ (ground effect)."""
    thrusts = np.asarray(thrusts, dtype=float)
    torque_thrusts = thrusts if torque_thrusts is None else np.asarray(torque_thrusts)
    t1, t2, t3, t4 = thrusts
    l, kappa = vehicle.arm_m, vehicle.actuator.torque_per_thrust()
    return np.array([l * (-t1 + t2 + t3 - t4), l * (t1 - t2 + t3 - t4),
                     kappa * float(np.dot(vehicle.spin, torque_thrusts))])


def rotor_thrusts(vehicle, cmd):
    return vehicle.actuator.thrust_coeff * np.asarray(cmd, dtype=float) ** 2


@pytest.fixture(scope="module")
def nominal(thesis):
    return Model.from_vehicle(thesis)


def with_effect(variant, name, **params):
    return Model.from_vehicle(variant(effects={name: params}))


def test_an_effect_at_its_default_parameters_changes_nothing(variant, nominal):
    state = initial_state(2, position=(0, 0, -1), euler=(0.2, -0.1, 0.5), velocity=(1, -2, 0.5),
                          rates=(0.3, -0.2, 0.1))
    cmd = np.tile(UNEQUAL, (2, 1))
    expected = step(nominal, state, cmd, DT)
    for name in ("drag", "thrust_gain", "motor_imbalance", "com_offset", "external_force"):
        model = Model.from_vehicle(variant(effects={name: {}}))
        np.testing.assert_allclose(step(model, state, cmd, DT), expected, rtol=0, atol=1e-15,
                                   err_msg=name)
    sag = with_effect(variant, "battery_sag", s_per_s=0.0)
    np.testing.assert_allclose(step(sag, state, cmd, DT, t=30.0), expected, atol=1e-15)


# --- drag -------------------------------------------------------------------------------------

def test_drag_is_the_linear_plus_quadratic_body_frame_force_of_the_spec(
        variant, nominal, accelerations, thesis):
    d_xy, d_z, c_xy, c_z = 0.3, 0.5, 0.07, 0.11
    model = with_effect(variant, "drag", d_xy=d_xy, d_z=d_z, c_xy=c_xy, c_z=c_z)
    v_b = np.array([1.5, -2.0, 0.7])
    # A tilted, yawed vehicle: the force acts on body-frame velocity, in the body frame.
    state = initial_state(position=(0, 0, -3), euler=(0.4, -0.3, 1.2), velocity=v_b)[0]
    cmd = np.full(4, 600.0)
    force = (-np.array([d_xy, d_xy, d_z]) * v_b
             - np.array([c_xy, c_xy, c_z]) * np.abs(v_b) * v_b)
    delta = accelerations(model, state, cmd) - accelerations(nominal, state, cmd)
    np.testing.assert_allclose(delta[:3], force / thesis.mass_kg, rtol=1e-12)
    np.testing.assert_array_equal(delta[3:], 0.0)
    assert np.all(delta[:3] * v_b < 0)   # against the motion, on every axis


def test_drag_slows_a_coasting_vehicle(variant, nominal):
    model = with_effect(variant, "drag", d_xy=0.5, c_xy=0.1)
    state = initial_state(position=(0, 0, -3), velocity=(4.0, 0.0, 0.0))
    cmd = np.full((1, 4), 588.2)
    assert step(model, state, cmd, DT)[0, 3] < step(nominal, state, cmd, DT)[0, 3] < 4.0 + 1e-9


# --- motor lag --------------------------------------------------------------------------------

def test_motor_lag_makes_the_rotor_speed_a_state(variant):
    model = with_effect(variant, "motor_lag", tau_s=0.05)
    assert model.dim == LAGGED_DIM == 17
    state = initial_state(3, motor=400.0)
    assert state.shape == (3, 17)
    assert step(model, state, np.full((3, 4), 500.0), DT).shape == (3, 17)


@pytest.mark.parametrize("n", [1, 3], ids=["single", "batch"])
def test_after_one_time_constant_the_rotor_covers_one_minus_one_over_e_of_the_gap(variant, n):
    tau = 0.1
    model = with_effect(variant, "motor_lag", tau_s=tau)
    start = np.array([200.0, 300.0, 700.0, 750.0])
    target = np.array([600.0, 600.0, 150.0, 400.0])
    state = initial_state(n, position=(0, 0, -50), motor=start)
    for _ in range(5):   # 5 × 0.02 s = τ
        state = step(model, state, np.tile(target, (n, 1)), DT, substeps=4)
    covered = (state[:, MOTOR] - start) / (target - start)
    np.testing.assert_allclose(covered, 1.0 - math.exp(-1.0), rtol=1e-6)


def test_with_motor_lag_thrust_follows_the_lagged_rotor_speed_not_the_command(
        variant, accelerations, thesis):
    tau = 0.05
    model = with_effect(variant, "motor_lag", tau_s=tau)
    actual = np.array([300.0, 350.0, 400.0, 450.0])
    cmd = np.array([700.0, 700.0, 700.0, 700.0])
    state = initial_state(position=(0, 0, -5), motor=actual)[0]
    acc = accelerations(model, state, cmd)
    thrusts = rotor_thrusts(thesis, actual)
    np.testing.assert_allclose(acc[:3], [0, 0, -thrusts.sum() / thesis.mass_kg], rtol=1e-13)
    np.testing.assert_allclose(acc[3:6], spec_torque(thesis, thrusts) / thesis.inertia_kgm2,
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(acc[6:], (cmd - actual) / tau, rtol=1e-14)


def test_with_motor_lag_a_vehicle_commanded_to_hover_from_idle_first_sinks(variant, thesis):
    model = with_effect(variant, "motor_lag", tau_s=0.08)
    hover = thesis.hover_command()
    state = initial_state(position=(0, 0, -5), motor=100.0)
    lagged = step(model, state, np.full((1, 4), hover), DT)
    assert lagged[0, 5] > 0.1   # still falling: the rotors have not spun up yet
    at_speed = initial_state(position=(0, 0, -5), motor=hover)
    np.testing.assert_allclose(step(model, at_speed, np.full((1, 4), hover), DT)[0, :13],
                               at_speed[0, :13], atol=1e-12)


# --- ground effect ----------------------------------------------------------------------------

RADIUS = 0.2


@pytest.mark.parametrize("height, factor", [
    (0.15, 1.0 / (1.0 - (RADIUS / (4 * 0.15)) ** 2)),    # = 1.125
    (0.4, 1.0 / (1.0 - (RADIUS / (4 * 0.4)) ** 2)),
    (0.06, 4.0 / 3.0),                                   # below R/2: clamped at h = R/2
    (0.0, 4.0 / 3.0),                                    # on the floor: clamped
], ids=["h=0.15", "h=0.4", "h=0.06 (clamped)", "h=0 (clamped)"])
def test_ground_effect_raises_thrust_by_the_spec_factor_at_a_known_height(
        variant, nominal, accelerations, height, factor):
    model = with_effect(variant, "ground_effect", rotor_radius_m=RADIUS)
    state = initial_state(position=(0, 0, -height))[0]
    cmd = np.full(4, 500.0)
    ratio = accelerations(model, state, cmd)[2] / accelerations(nominal, state, cmd)[2]
    assert ratio == pytest.approx(factor, rel=1e-13)


def test_ground_effect_fades_far_from_the_floor(variant, nominal, accelerations):
    model = with_effect(variant, "ground_effect", rotor_radius_m=RADIUS)
    cmd = np.full(4, 500.0)
    ratios = []
    for height in (0.1, 0.2, 0.5, 1.0, 3.0, 20.0):
        state = initial_state(position=(0, 0, -height))[0]
        ratios.append(accelerations(model, state, cmd)[2] / accelerations(nominal, state, cmd)[2])
    assert np.all(np.diff(ratios) < 0)
    assert ratios[-1] == pytest.approx(1.0, abs=1e-5)


def test_ground_effect_uses_each_rotors_own_height_and_rights_a_tilted_vehicle(
        variant, accelerations, thesis):
    model = with_effect(variant, "ground_effect", rotor_radius_m=RADIUS)
    roll = 0.3   # right side down: the right rotors are nearer the floor
    state = initial_state(position=(0, 0, -0.2), euler=(roll, 0.1, 0.4))[0]
    cmd = np.full(4, 500.0)
    rot = rotations.rotation_matrix(state[QUAT])
    rotors = thesis.arm_m * np.stack([RX, RY, np.zeros(4)], axis=1)
    heights = np.maximum(-(state[2] + (rotors @ rot.T)[:, 2]), RADIUS / 2)
    base = rotor_thrusts(thesis, cmd)
    lift = base / (1.0 - (RADIUS / (4.0 * heights)) ** 2)
    acc = accelerations(model, state, cmd)
    assert acc[2] == pytest.approx(-lift.sum() / thesis.mass_kg, rel=1e-13)
    np.testing.assert_allclose(acc[3:5], spec_torque(thesis, lift)[:2] / thesis.inertia_kgm2[:2],
                               rtol=1e-12)
    assert acc[3] < 0   # the extra lift on the low (right) side rolls it back to the left


# --- thrust gain, motor imbalance -------------------------------------------------------------

def test_thrust_gain_scales_thrust_and_every_torque_by_k(variant, nominal, accelerations):
    k = 0.83
    model = with_effect(variant, "thrust_gain", k=k)
    state = initial_state(position=(0, 0, -3), euler=(0.1, 0.2, 0.3))[0]
    scaled, plain = accelerations(model, state, UNEQUAL), accelerations(nominal, state, UNEQUAL)
    assert abs(plain[5]) > 0   # the command does yaw
    np.testing.assert_allclose(scaled, k * plain, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_motor_imbalance_scales_one_motors_thrust_and_torque(
        variant, nominal, accelerations, thesis, motor):
    k = 0.9
    model = with_effect(variant, "motor_imbalance", motor=motor, k=k)
    hover = np.full(4, thesis.hover_command())
    thrusts = rotor_thrusts(thesis, hover)
    thrusts[motor - 1] *= k
    acc = accelerations(model, initial_state(position=(0, 0, -3))[0], hover)
    np.testing.assert_allclose(acc[2], -thrusts.sum() / thesis.mass_kg, rtol=1e-14)
    np.testing.assert_allclose(acc[3:6], spec_torque(thesis, thrusts) / thesis.inertia_kgm2,
                               rtol=1e-12)


def test_a_weak_front_right_motor_rolls_right_pitches_down_and_yaws_counter_clockwise(
        variant, accelerations, thesis):
    model = with_effect(variant, "motor_imbalance", motor=1, k=0.9)
    hover = np.full(4, thesis.hover_command())
    p_dot, q_dot, r_dot = accelerations(model, initial_state(position=(0, 0, -3))[0], hover)[3:6]
    assert p_dot > 0 and q_dot < 0
    # Motor 1 spins counter-clockwise: less of its reaction torque, so the body yaws
    # counter-clockwise seen from above (negative about NED's z).
    assert r_dot < 0


# --- centre-of-mass offset ----------------------------------------------------------------------

def test_com_offset_adds_the_torque_dy_t_minus_dx_t_zero(variant, nominal, accelerations, thesis):
    dx, dy = 0.012, -0.007
    model = with_effect(variant, "com_offset", dx_m=dx, dy_m=dy)
    state = initial_state(position=(0, 0, -3))[0]
    delta = accelerations(model, state, UNEQUAL) - accelerations(nominal, state, UNEQUAL)
    total = rotor_thrusts(thesis, UNEQUAL).sum()
    np.testing.assert_allclose(delta[3:6], np.array([dy * total, -dx * total, 0.0])
                               / thesis.inertia_kgm2, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(delta[:3], 0.0)


def test_a_forward_centre_of_mass_pitches_the_nose_down(variant, thesis):
    model = with_effect(variant, "com_offset", dx_m=0.01)
    state = initial_state(position=(0, 0, -5))
    for _ in range(25):
        state = step(model, state, np.full((1, 4), thesis.hover_command()), DT)
    roll, pitch, _ = rotations.to_euler(state[0, QUAT])
    assert pitch < -0.01 and roll == pytest.approx(0.0, abs=1e-12)


def test_a_centre_of_mass_to_the_right_rolls_the_vehicle_right(variant, thesis):
    model = with_effect(variant, "com_offset", dy_m=0.01)
    state = initial_state(position=(0, 0, -5))
    for _ in range(25):
        state = step(model, state, np.full((1, 4), thesis.hover_command()), DT)
    roll, pitch, _ = rotations.to_euler(state[0, QUAT])
    assert roll > 0.01 and pitch == pytest.approx(0.0, abs=1e-12)


# --- inertia -------------------------------------------------------------------------------------

def test_the_inertia_effect_makes_the_angular_acceleration_torque_over_the_true_inertia(
        variant, accelerations, thesis):
    true = np.array([0.07, 0.045, 0.2])
    model = with_effect(variant, "inertia", ixx=true[0], iyy=true[1], izz=true[2])
    acc = accelerations(model, initial_state(position=(0, 0, -3))[0], UNEQUAL)
    expected = spec_torque(thesis, rotor_thrusts(thesis, UNEQUAL)) / true
    np.testing.assert_allclose(acc[3:6], expected, rtol=1e-12)


def test_the_inertia_effect_may_change_one_axis_and_keep_the_others_nominal(variant, thesis):
    model = with_effect(variant, "inertia", izz=0.15)
    assert model.inertia == (thesis.inertia_kgm2[0], thesis.inertia_kgm2[1], 0.15)
    assert model.vehicle.inertia_kgm2 == thesis.inertia_kgm2   # the nominal value is kept


# --- external force -------------------------------------------------------------------------------

@pytest.mark.parametrize("euler", [(0.0, 0.0, np.pi / 2), (0.3, -0.4, 2.0)],
                         ids=["yawed 90°", "tilted and yawed"])
def test_the_external_force_is_a_world_force_felt_rotated_into_the_body(
        variant, nominal, accelerations, thesis, euler):
    f_world = np.array([1.2, -0.6, 0.4])
    model = with_effect(variant, "external_force", fx_n=f_world[0], fy_n=f_world[1],
                        fz_n=f_world[2])
    state = initial_state(position=(0, 0, -3), euler=euler)[0]
    cmd = np.full(4, 600.0)
    delta = accelerations(model, state, cmd) - accelerations(nominal, state, cmd)
    rot = rotations.rotation_matrix(state[QUAT])
    np.testing.assert_allclose(delta[:3], rot.T @ f_world / thesis.mass_kg, rtol=1e-12,
                               atol=1e-15)
    np.testing.assert_array_equal(delta[3:], 0.0)
    if euler == (0.0, 0.0, np.pi / 2):   # nose east: a north force pushes to the body's left
        np.testing.assert_allclose(delta[:3] * thesis.mass_kg, [-0.6, -1.2, 0.4], atol=1e-15)


def test_a_hovering_yawed_vehicle_is_pushed_along_the_world_force(variant, thesis):
    f_world = np.array([1.2, -0.6, 0.4])
    model = with_effect(variant, "external_force", fx_n=f_world[0], fy_n=f_world[1],
                        fz_n=f_world[2])
    state = initial_state(position=(0, 0, -10), euler=(0.0, 0.0, 2.0))
    for _ in range(50):   # 1 s
        state = step(model, state, np.full((1, 4), thesis.hover_command()), DT)
    np.testing.assert_allclose(world_velocity(state)[0], f_world / thesis.mass_kg * 1.0,
                               atol=1e-9)
    np.testing.assert_array_equal(state[0, RATE], 0.0)


# --- battery sag ----------------------------------------------------------------------------------

def test_battery_sag_scales_thrust_and_torque_by_one_minus_s_t(variant, nominal, accelerations):
    s = 0.02
    model = with_effect(variant, "battery_sag", s_per_s=s)
    state = initial_state(position=(0, 0, -3))[0]
    plain = accelerations(nominal, state, UNEQUAL)
    for t in (0.0, 5.0, 10.0):
        np.testing.assert_allclose(accelerations(model, state, UNEQUAL, t=t), (1 - s * t) * plain,
                                   rtol=1e-12, atol=1e-14)


def test_battery_sag_scales_thrust_and_torque_by_the_squared_voltage_ratio(
        variant, nominal, accelerations):
    model = with_effect(variant, "battery_sag", v_ref=16.8)
    state = initial_state(position=(0, 0, -3))[0]
    plain = accelerations(nominal, state, UNEQUAL)
    np.testing.assert_allclose(accelerations(model, state, UNEQUAL, vbat=15.12),
                               (15.12 / 16.8) ** 2 * plain, rtol=1e-12, atol=1e-14)


def test_battery_sag_uses_the_flight_time_and_voltage_given_to_step(variant, thesis):
    hover = np.full((2, 4), thesis.hover_command())
    state = initial_state(2, position=(0, 0, -3))
    linear = with_effect(variant, "battery_sag", s_per_s=0.01)
    early = step(linear, state, hover, DT, t=0.0)
    late = step(linear, state, hover, DT, t=20.0)   # 20 % less thrust: sinks faster
    assert late[0, 5] > early[0, 5] > -1e-12
    voltage = with_effect(variant, "battery_sag", v_ref=16.8)
    low, full = step(voltage, state, hover, DT, vbat=np.array([14.0, 16.8]))
    assert low[5] > 0.05 and abs(full[5]) < 1e-9


@pytest.mark.parametrize("n", [1, 3], ids=["single", "batch"])
def test_battery_sag_with_a_reference_voltage_but_no_voltage_is_an_error(variant, n):
    model = with_effect(variant, "battery_sag", v_ref=16.8)
    with pytest.raises(ValueError, match="vbat"):
        step(model, initial_state(n, position=(0, 0, -3)), np.full((n, 4), 500.0), DT)


# --- the state layout is independent of the effects ------------------------------------------------

def test_only_motor_lag_adds_states(variant):
    for name, params in {"drag": {"d_xy": 0.1}, "ground_effect": {"rotor_radius_m": 0.1},
                         "inertia": {"ixx": 0.06}, "battery_sag": {"s_per_s": 0.01}}.items():
        assert with_effect(variant, name, **params).dim == RIGID_DIM


def test_battery_sag_takes_one_flight_time_per_vehicle_of_a_batch(variant):
    """Windows of different flights are stepped together; each keeps its own time."""
    model = Model.from_vehicle(variant(effects={"battery_sag": {"s_per_s": 0.01}}))
    hover = model.vehicle.hover_command()
    state = initial_state(3, position=(0.0, 0.0, -5.0))
    cmd = np.full((3, 4), hover)
    times = np.array([0.0, 10.0, 30.0])
    together = step(model, state, cmd, 0.02, t=times)
    for i, t in enumerate(times):
        alone = step(model, state[i:i + 1], cmd[i:i + 1], 0.02, t=float(t))
        np.testing.assert_allclose(together[i], alone[0], rtol=0, atol=1e-15)
    assert together[0, VEL.start + 2] < together[1, VEL.start + 2] < together[2, VEL.start + 2]
