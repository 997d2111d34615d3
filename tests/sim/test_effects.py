"""Each model extension of SPEC §5 moves the dynamics in its documented direction by its
documented amount: the applied accelerations with the effect against those without, and
against the SPEC formula computed here by hand."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim import rotations
from sim.controllers.pid import PIDController
from sim.dynamics import Model, full_state, step
from sim.effects import MocapMisalignment, MotorDelay, torque_authority_nm
from sim.errors import ConfigError
from sim.flight import fly, measured_pose
from sim.state import LAGGED_DIM, MOTOR, QUAT, RATE, RIGID_DIM, VEL, initial_state, world_velocity
from sim.trajectories import TRAJECTORIES
from sim.vehicle import load_vehicle, save_vehicle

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


# --- motor gains ----------------------------------------------------------------------------------

def test_motor_gains_scale_each_motors_thrust_and_torque_by_its_own_gain(
        variant, accelerations, thesis):
    gains = np.array([1.04, 0.95, 1.0, 0.97])
    model = with_effect(variant, "motor_gains", k=gains.tolist())
    thrusts = rotor_thrusts(thesis, UNEQUAL) * gains
    acc = accelerations(model, initial_state(position=(0, 0, -3))[0], UNEQUAL)
    np.testing.assert_allclose(acc[:3], [0, 0, -thrusts.sum() / thesis.mass_kg], rtol=1e-13)
    np.testing.assert_allclose(acc[3:6], spec_torque(thesis, thrusts) / thesis.inertia_kgm2, rtol=1e-12)


def test_equal_motor_gains_are_one_thrust_gain_and_unit_gains_are_no_effect(variant, nominal):
    state = initial_state(2, position=(0, 0, -1), euler=(0.2, -0.1, 0.5), rates=(0.3, -0.2, 0.1))
    cmd = np.tile(UNEQUAL, (2, 1))
    np.testing.assert_array_equal(step(with_effect(variant, "motor_gains", k=[1.0] * 4), state, cmd, DT),
                                  step(nominal, state, cmd, DT))
    np.testing.assert_allclose(step(with_effect(variant, "motor_gains", k=[0.9] * 4), state, cmd, DT),
                               step(with_effect(variant, "thrust_gain", k=0.9), state, cmd, DT),
                               rtol=0, atol=1e-14)


# --- torque bias ----------------------------------------------------------------------------------

def test_torque_bias_adds_a_constant_body_torque_over_the_true_inertia(variant, accelerations, thesis):
    tau = np.array([0.02, -0.015, 0.004])
    true_inertia = np.array([0.06, 0.05, 0.11])
    for effects, inertia in (({}, np.array(thesis.inertia_kgm2)),
                             ({"inertia": dict(zip(("ixx", "iyy", "izz"), true_inertia))}, true_inertia)):
        base = Model.from_vehicle(variant(effects=effects))
        model = Model.from_vehicle(variant(effects=effects | {"torque_bias": dict(
            zip(("tx_nm", "ty_nm", "tz_nm"), tau))}))
        state = initial_state(position=(0, 0, -3), euler=(0.3, 0.1, -1.0), velocity=(1, 0, 0),
                              rates=(0.2, 0.1, -0.3))[0]
        delta = accelerations(model, state, UNEQUAL) - accelerations(base, state, UNEQUAL)
        np.testing.assert_allclose(delta[3:6], tau / inertia, rtol=1e-10)
        np.testing.assert_array_equal(delta[:3], 0.0)


def test_a_positive_roll_bias_rolls_a_hovering_vehicle_right(variant, thesis):
    tx = 0.01
    model = with_effect(variant, "torque_bias", tx_nm=tx)
    state = initial_state(position=(0, 0, -5))
    for _ in range(10):   # 0.2 s
        state = step(model, state, np.full((1, 4), thesis.hover_command()), DT)
    roll, pitch, yaw = rotations.to_euler(state[0, QUAT])
    # constant angular acceleration from rest: φ = ½ (tx / Ixx) t²
    assert roll == pytest.approx(0.5 * tx / thesis.inertia_kgm2[0] * 0.2 ** 2, rel=1e-6)
    assert pitch == pytest.approx(0.0, abs=1e-12) and yaw == pytest.approx(0.0, abs=1e-12)


# --- motor delay ----------------------------------------------------------------------------------

def delayed(variant, delay_s, period_s=DT, **more):
    return Model.from_vehicle(variant(effects={"motor_delay": {"delay_s": delay_s}, **more}),
                              period_s=period_s)


def test_motor_delay_keeps_the_last_commands_in_the_state_newest_first(variant):
    model = delayed(variant, 0.05)   # 2.5 ticks: three commands are still to come
    assert model.delay_slots == 3 and model.dim == RIGID_DIM + 12
    state = full_state(model, initial_state(2, position=(0, 0, -5)), 588.0)
    for c in (500.0, 600.0, 700.0):
        state = step(model, state, np.full((2, 4), c), DT)
    np.testing.assert_array_equal(state[:, model.history].reshape(2, 3, 4)[:, :, 0],
                                  [[700.0, 600.0, 500.0]] * 2)


def test_a_delayed_climb_starts_exactly_the_delay_later(variant, thesis):
    """Hovering, then full thrust at t = 0 with d = 1.5 ticks: nothing changes for 1.5 ticks,
    then the vehicle accelerates at (4 ct Ω² − m g)/m (level: pure vertical motion)."""
    d = 0.03
    model = delayed(variant, d)
    hover, full = thesis.hover_command(), 700.0
    state = full_state(model, initial_state(1, position=(0, 0, -5)), hover)
    climb = 4 * thesis.actuator.thrust_coeff * full ** 2 / thesis.mass_kg - thesis.gravity_mps2
    # tick 1 and 2: the motors still see the hover command, then full thrust for 0.01 s
    for k, active_s in ((1, 0.0), (2, 2 * DT - d), (3, 3 * DT - d)):
        state = step(model, state, np.full((1, 4), full), DT)
        assert state[0, VEL.start + 2] == pytest.approx(-climb * active_s, abs=1e-12), k


@pytest.mark.parametrize("ticks", [1, 2])
def test_a_delay_of_whole_ticks_flies_the_nominal_trajectory_that_many_ticks_late(
        variant, nominal, thesis, ticks):
    model = delayed(variant, ticks * DT)
    rng = np.random.default_rng(3)
    commands = thesis.hover_command() + rng.uniform(-40, 40, (12, 4))
    hover = thesis.hover_command()
    x_nom = initial_state(1, position=(0, 0, -5))
    x_del = full_state(model, x_nom, hover)
    for k in range(12):
        x_del = step(model, x_del, commands[k:k + 1], DT)
        late = commands[k - ticks:k - ticks + 1] if k >= ticks else np.full((1, 4), hover)
        x_nom = step(nominal, x_nom, late, DT)
        np.testing.assert_allclose(x_del[:, :RIGID_DIM], x_nom, rtol=0, atol=1e-12)


def test_motor_delay_acts_before_motor_lag(variant, thesis):
    """The lag follows the delayed command: during the dead time the rotors do not move."""
    model = delayed(variant, 0.04, motor_lag={"tau_s": 0.05})
    assert model.dim == LAGGED_DIM + 8
    state = full_state(model, initial_state(1, position=(0, 0, -5)), 400.0)
    for _ in range(2):
        state = step(model, state, np.full((1, 4), 700.0), DT, substeps=4)
    np.testing.assert_allclose(state[0, MOTOR], 400.0, atol=1e-9)
    state = step(model, state, np.full((1, 4), 700.0), DT, substeps=4)
    covered = (state[0, MOTOR] - 400.0) / 300.0
    np.testing.assert_allclose(covered, 1.0 - math.exp(-DT / 0.05), rtol=1e-5)


def test_a_delayed_model_needs_its_period_and_steps_only_at_it(variant):
    vehicle = variant(effects={"motor_delay": {"delay_s": 0.03}})
    unknown = Model.from_vehicle(vehicle)
    with pytest.raises(ValueError, match="period_s"):
        step(unknown, initial_state(1, position=(0, 0, -5)), np.full((1, 4), 500.0), DT)
    model = Model.from_vehicle(vehicle, period_s=DT)
    with pytest.raises(ValueError, match="0.01"):
        step(model, full_state(model, initial_state(1)), np.full((1, 4), 500.0), 0.01)


def test_a_flight_of_a_delayed_vehicle_needs_the_model_built_for_its_period(variant, thesis):
    vehicle = variant(effects={"motor_delay": {"delay_s": 0.03}})
    for model in (Model.from_vehicle(vehicle), Model.from_vehicle(vehicle, period_s=0.01)):
        with pytest.raises(ValueError, match="period_s=0.02"):
            fly(model, PIDController(thesis), TRAJECTORIES["square_z"], period_s=DT)


def test_a_delayed_vehicle_flies_the_pid_baseline_and_logs_its_commands(variant, thesis):
    model = Model.from_vehicle(variant(effects={"motor_delay": {"delay_s": 0.03}}), period_s=DT)
    flight = fly(model, PIDController(thesis), TRAJECTORIES["square_z"], period_s=DT)
    assert flight.completed and flight.state.shape[1] == model.dim
    # the history slots hold the commands of the last two ticks, newest first
    np.testing.assert_array_equal(flight.state[5, model.history].reshape(2, 4), flight.command[[4, 3]])


# --- motion-capture misalignment ------------------------------------------------------------------

MISALIGNED = {"roll_rad": 0.03, "pitch_rad": -0.02, "yaw_rad": 0.05}


def test_mocap_misalignment_leaves_the_dynamics_alone(variant, nominal):
    model = with_effect(variant, "mocap_misalignment", **MISALIGNED)
    state = initial_state(3, position=(0, 0, -1), euler=(0.2, -0.1, 0.5), velocity=(1, -2, 0.5),
                          rates=(0.3, -0.2, 0.1))
    cmd = np.tile(UNEQUAL, (3, 1))
    np.testing.assert_array_equal(step(model, state, cmd, DT), step(nominal, state, cmd, DT))


def test_a_level_vehicle_is_measured_tilted_by_the_misalignment(variant):
    model = with_effect(variant, "mocap_misalignment", roll_rad=0.05)
    state = initial_state(1, position=(1, 2, -3), euler=(0.0, 0.0, 0.7))
    pos, quat = measured_pose(model, state)
    np.testing.assert_array_equal(pos, state[:, :3])
    # q_true ⊗ q_m: a roll about the body x axis after the yaw, so the Euler angles just add
    np.testing.assert_allclose(rotations.to_euler(quat)[0], [0.05, 0.0, 0.7], atol=1e-15)


def test_the_misaligned_attitude_is_the_true_one_turned_in_the_body_frame(variant):
    fx = MocapMisalignment(**MISALIGNED)
    true = initial_state(1, euler=(0.4, -0.3, 2.0))[:, QUAT]
    measured = fx.measured(true)
    r_m = rotations.rotation_matrix(rotations.from_euler(0.03, -0.02, 0.05))
    np.testing.assert_allclose(rotations.rotation_matrix(measured)[0],
                               rotations.rotation_matrix(true)[0] @ r_m, atol=1e-15)
    np.testing.assert_allclose(fx.true(measured), true, atol=1e-15)


def test_a_simulated_flight_logs_the_misaligned_attitude(variant, thesis):
    model = with_effect(variant, "mocap_misalignment", **MISALIGNED)
    flight = fly(model, PIDController(thesis), TRAJECTORIES["square_z"], period_s=DT)
    fx = model.vehicle.effects.mocap_misalignment
    np.testing.assert_allclose(flight.measured_quat, fx.measured(flight.state[:, QUAT]), atol=1e-15)


# --- the new effects: batched == single, vehicle.yaml round trip ------------------------------------

NEW_EFFECTS = {
    "motor_gains": {"k": [1.04, 0.95, 1.0, 0.97]},
    "torque_bias": {"tx_nm": 0.01, "ty_nm": -0.005, "tz_nm": 0.002},
    "motor_delay": {"delay_s": 0.035},
    "mocap_misalignment": MISALIGNED,
}


@pytest.mark.parametrize("name", list(NEW_EFFECTS) + ["all four"])
def test_a_batch_with_a_new_effect_steps_each_vehicle_as_it_steps_alone(variant, name):
    effects = NEW_EFFECTS if name == "all four" else {name: NEW_EFFECTS[name]}
    model = Model.from_vehicle(variant(effects=effects | {"motor_lag": {"tau_s": 0.04}}), period_s=DT)
    rng = np.random.default_rng(5)
    rigid = initial_state(4, position=(0, 0, -3))
    rigid[:, VEL] = rng.normal(0, 1, (4, 3))
    rigid[:, RATE] = rng.normal(0, 0.5, (4, 3))
    together = full_state(model, rigid, rng.uniform(400, 700, (4, 4)))
    alone = [together[i:i + 1] for i in range(4)]
    for _ in range(6):
        cmd = rng.uniform(400, 700, (4, 4))
        together = step(model, together, cmd, DT, substeps=2)
        alone = [step(model, a, cmd[i:i + 1], DT, substeps=2) for i, a in enumerate(alone)]
    np.testing.assert_allclose(together, np.concatenate(alone), rtol=0, atol=1e-11)


def test_a_batch_of_different_delays_steps_each_as_a_model_of_its_own(variant):
    """The discrepancy tool flies many parameter values at once: delay_s as an array [N]."""
    delays = np.array([0.0, 0.013, 0.02, 0.047])
    base = variant(effects={"motor_delay": {"delay_s": 0.01}})
    bank = Model.from_vehicle(dataclasses.replace(
        base, effects=dataclasses.replace(base.effects, motor_delay=MotorDelay(delays))), period_s=DT)
    rng = np.random.default_rng(8)
    cmd = rng.uniform(450, 700, (5, 4, 4))
    x = full_state(bank, initial_state(4, position=(0, 0, -3)), 588.0)
    for c in cmd:
        x = step(bank, x, c, DT)
    for i, d in enumerate(delays):
        own = Model.from_vehicle(variant(effects={"motor_delay": {"delay_s": float(d)}}), period_s=DT)
        y = full_state(own, initial_state(1, position=(0, 0, -3)), 588.0)
        for c in cmd:
            y = step(own, y, c[i:i + 1], DT)
        np.testing.assert_allclose(x[i, :RIGID_DIM], y[0, :RIGID_DIM], rtol=0, atol=1e-12)


def test_the_new_effects_survive_a_round_trip_through_vehicle_yaml(variant, tmp_path):
    vehicle = variant(effects=NEW_EFFECTS)
    save_vehicle(vehicle, tmp_path / "v.yaml")
    again = load_vehicle(tmp_path / "v.yaml")
    assert again.effects == vehicle.effects
    assert again.effects.to_mapping() == NEW_EFFECTS
    assert again.effects.motor_gains.k == (1.04, 0.95, 1.0, 0.97)


@pytest.mark.parametrize("effects, key", [
    ({"motor_gains": {"k": [1.0, 1.0, 1.0]}}, "effects.motor_gains.k"),
    ({"motor_gains": {"k": [1.0, 1.6, 1.0, 1.0]}}, "effects.motor_gains.k"),
    ({"motor_gains": {"k": [1.0, "x", 1.0, 1.0]}}, "effects.motor_gains.k"),
    ({"motor_delay": {"delay_s": 0.2}}, "effects.motor_delay.delay_s"),
    ({"motor_delay": {"delay_s": -0.01}}, "effects.motor_delay.delay_s"),
    ({"mocap_misalignment": {"pitch_rad": 0.2}}, "effects.mocap_misalignment.pitch_rad"),
    ({"torque_bias": {"tx_nm": float("nan")}}, "effects.torque_bias.tx_nm"),
], ids=["three gains", "gain 1.6", "a gain not a number", "delay 0.2 s", "negative delay",
        "misaligned 11.5°", "NaN bias"])
def test_a_new_effect_outside_its_physical_range_is_refused_naming_the_key(variant, effects, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        variant(effects=effects)


def test_the_torque_authority_is_what_four_motors_can_cancel_at_hover():
    # hover 1 N per motor, range 0.2–1.5 N: each motor can move 0.5 N
    tx, ty, tz = torque_authority_nm(0.1, 0.01, 1.0, 0.2, 1.5)
    assert (tx, ty, tz) == pytest.approx((4 * 0.1 * 0.5, 4 * 0.1 * 0.5, 4 * 0.01 * 0.5))
