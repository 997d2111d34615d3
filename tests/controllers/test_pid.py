"""The cascaded PD controller and its allocation (sim.controllers.pid, SPEC §2 and §4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import rotations
from sim.controllers.pid import PIDConfig, PIDController, allocate, mixer_matrix
from sim.dynamics import Model, step
from sim.state import initial_state
from sim.vehicle import bundled_vehicle, load_vehicle, parse_vehicle

SEED = 20240612


@pytest.fixture(scope="module")
def thesis():
    return load_vehicle(bundled_vehicle("thesis"))


@pytest.fixture(scope="module")
def crazyflie():
    return load_vehicle(bundled_vehicle("crazyflie21"))


def spec_wrench(vehicle, thrusts: np.ndarray) -> np.ndarray:
    """(T, τx, τy, τz) of rotor thrusts [N, 4], written out as in SPEC §4."""
    t1, t2, t3, t4 = thrusts.T
    arm, kappa = vehicle.arm_m, vehicle.actuator.torque_per_thrust()
    yaw = sum(s * kappa * ti for s, ti in zip(vehicle.spin, (t1, t2, t3, t4)))
    return np.stack([t1 + t2 + t3 + t4, arm * (-t1 + t2 + t3 - t4), arm * (t1 - t2 + t3 - t4), yaw],
                    axis=1)


@pytest.mark.parametrize("name", ["thesis", "crazyflie"])
def test_mixer_matrix_gives_the_spec_wrench_of_the_rotor_thrusts(name, request):
    vehicle = request.getfixturevalue(name)
    thrusts = np.random.default_rng(SEED).uniform(0.0, 10.0, (50, 4))
    np.testing.assert_allclose(thrusts @ mixer_matrix(vehicle).T, spec_wrench(vehicle, thrusts),
                               rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["thesis", "crazyflie"])
def test_mixer_matrix_times_the_allocation_recovers_the_wrench(name, request):
    vehicle = request.getfixturevalue(name)
    controller = PIDController(vehicle)
    hover = vehicle.mass_kg * vehicle.gravity_mps2
    rng = np.random.default_rng(SEED)
    lever = np.array([vehicle.arm_m, vehicle.arm_m, vehicle.actuator.torque_per_thrust()])
    wrench = np.column_stack([rng.uniform(0.8, 1.2, 20) * hover,
                              rng.uniform(-0.05, 0.05, (20, 3)) * hover * lever])
    thrusts = wrench @ controller.allocation.T
    np.testing.assert_allclose(thrusts @ mixer_matrix(vehicle).T, wrench, rtol=1e-10,
                               atol=1e-12 * hover)
    # ... and through the actuator: commands whose thrusts give the wrench (none saturated).
    commands = allocate(vehicle, controller.allocation, wrench)
    act = vehicle.actuator
    assert ((commands > act.min) & (commands < act.max)).all()
    np.testing.assert_allclose(act.thrust(commands) @ mixer_matrix(vehicle).T, wrench, rtol=1e-9,
                               atol=1e-9 * hover)


def test_allocate_lets_the_collective_thrust_give_way_to_keep_the_torques(thesis):
    controller = PIDController(thesis)
    act = thesis.actuator
    t_max = float(act.thrust(np.array(act.max)))
    torque_y = 4 * thesis.arm_m * 0.05 * t_max      # ±0.05 t_max on the front/rear pairs
    wrench = np.array([[3.9 * t_max, 0.0, torque_y, 0.0]])   # front rotors asked for 1.025 t_max
    commands = allocate(thesis, controller.allocation, wrench)
    achieved = act.thrust(commands) @ mixer_matrix(thesis).T
    assert commands.max() == pytest.approx(act.max)
    assert achieved[0, 0] < wrench[0, 0]                   # less collective thrust ...
    np.testing.assert_allclose(achieved[0, 1:], wrench[0, 1:], atol=1e-9)   # ... same torques


def level_state(position=(0.0, 0.0, -1.0)) -> np.ndarray:
    return initial_state(1, position=position)


def test_hover_command_at_the_target_at_rest_is_the_hover_speed_on_every_motor(thesis):
    cmd = PIDController(thesis).update(level_state(), np.array([[0.0, 0.0, -1.0]]))
    hover = math.sqrt(thesis.mass_kg * thesis.gravity_mps2 / (4 * thesis.actuator.thrust_coeff))
    assert hover == pytest.approx(588.0, abs=1.0)                    # SPEC §3
    np.testing.assert_allclose(cmd, np.full((1, 4), hover), rtol=1e-9)


def test_hover_command_of_the_crazyflie_is_its_hover_pwm_on_every_motor(crazyflie):
    cmd = PIDController(crazyflie).update(level_state(), np.array([[0.0, 0.0, -1.0]]))
    np.testing.assert_allclose(cmd, np.full((1, 4), crazyflie.hover_command()), rtol=1e-9)
    weight = crazyflie.mass_kg * crazyflie.gravity_mps2
    np.testing.assert_allclose(crazyflie.actuator.thrust(cmd).sum(), weight, rtol=1e-9)


def test_a_target_north_pitches_the_nose_down_front_motors_slower_than_rear(thesis):
    cmd = PIDController(thesis).update(level_state(), np.array([[1.0, 0.0, -1.0]]))[0]
    m1, m2, m3, m4 = cmd
    assert max(m1, m3) < min(m2, m4)            # front (1, 3) slower than rear (2, 4)
    assert m1 == pytest.approx(m3) and m2 == pytest.approx(m4)    # no roll, no yaw
    # The desired pitch is negative (nose down): one control period later the vehicle
    # pitches down and nothing else.
    after = step(Model.from_vehicle(thesis), level_state(), cmd[None, :], 0.02)
    roll, pitch, yaw = rotations.to_euler(after[:, 6:10])[0]
    assert pitch < -1e-4
    assert abs(roll) < 1e-9 and abs(yaw) < 1e-9


def test_a_target_east_rolls_right_wing_down_left_motors_faster_than_right(thesis):
    cmd = PIDController(thesis).update(level_state(), np.array([[0.0, 1.0, -1.0]]))[0]
    m1, m2, m3, m4 = cmd
    assert min(m2, m3) > max(m1, m4)            # left (2, 3) faster than right (1, 4)
    after = step(Model.from_vehicle(thesis), level_state(), cmd[None, :], 0.02)
    roll, pitch, yaw = rotations.to_euler(after[:, 6:10])[0]
    assert roll > 1e-4
    assert abs(pitch) < 1e-9 and abs(yaw) < 1e-9


def extreme_states(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Far targets, fast motion, steep attitudes and fast rates."""
    angles = rng.uniform(-1.4, 1.4, (n, 3))
    state = np.zeros((n, 13))
    state[:, 0:3] = rng.uniform(-3.0, 3.0, (n, 3))
    state[:, 3:6] = rng.uniform(-10.0, 10.0, (n, 3))
    state[:, 6:10] = rotations.from_euler(angles[:, 0], angles[:, 1], angles[:, 2])
    state[:, 10:13] = rng.uniform(-20.0, 20.0, (n, 3))
    targets = rng.uniform(-20.0, 20.0, (n, 3))
    return state, targets


@pytest.mark.parametrize("name", ["thesis", "crazyflie"])
def test_saturation_keeps_every_command_within_the_actuator_range(name, request):
    vehicle = request.getfixturevalue(name)
    state, targets = extreme_states(2000, np.random.default_rng(SEED))
    cmd = PIDController(vehicle).update(state, targets)
    act = vehicle.actuator
    assert cmd.shape == (2000, 4)
    assert np.isfinite(cmd).all()
    assert cmd.min() >= act.min and cmd.max() <= act.max
    # The batch really is extreme: both ends of the range are reached.
    assert (cmd == act.min).any() and (cmd == act.max).any()


def hover_with_a_weak_motor(thesis, config: PIDConfig, seconds: float = 12.0) -> tuple[float, float]:
    """(largest position error [m], error at the end [m]) of a hover on true states that starts
    at the target with motor 1 at 80 %, unknown to the controller."""
    weak = parse_vehicle(thesis.to_mapping() | {"effects": {"motor_gains": {"k": [0.8, 1.0, 1.0, 1.0]}}},
                         "<weak motor>")
    model = Model.from_vehicle(weak)
    controller = PIDController(thesis, config)
    target = np.array([[0.0, 0.0, -1.0]])
    state, worst = level_state(), 0.0
    for _ in range(int(seconds / config.period_s)):
        state = step(model, state, controller.update(state, target), config.period_s)
        worst = max(worst, float(np.linalg.norm(state[0, 0:3] - target[0])))
    return worst, float(np.linalg.norm(state[0, 0:3] - target[0]))


def test_the_attitude_integral_cancels_a_weak_motor_that_the_pd_leaves_standing(thesis):
    pd_worst, pd_end = hover_with_a_weak_motor(thesis, PIDConfig.on_estimate(0.02))
    pid_worst, pid_end = hover_with_a_weak_motor(thesis, PIDConfig.on_estimate(0.02, attitude_ki_ratio=0.25))
    assert PIDConfig.on_estimate(0.02).attitude_ki_ratio == 0.0      # off in the runtime's tuning
    # The PD resists the torque only with a standing tilt, which drives the vehicle away until
    # the slow position integral catches up; the attitude integral cancels the torque itself.
    assert pd_worst > 1.0 and pd_end > 0.3
    assert pid_worst < 0.5 * pd_worst and pid_end < 0.1 * pd_end


def test_the_attitude_integral_stays_within_its_limit_and_zone(thesis):
    config = PIDConfig.on_estimate(0.02, attitude_ki_ratio=0.25, attitude_integral_limit_radps2=2.0)
    controller = PIDController(thesis, config)
    state = initial_state(1, position=(0.0, 0.0, -1.0), euler=(0.1, 0.0, 0.0))
    for _ in range(500):                     # a standing 0.1 rad roll error, inside the zone
        controller.update(state, np.array([[0.0, 0.0, -1.0]]))
    np.testing.assert_allclose(np.abs(controller.gains.att_ki * controller.attitude_integral)[0, 0], 2.0)
    frozen = controller.attitude_integral.copy()
    tilted = initial_state(1, position=(0.0, 0.0, -1.0), euler=(0.5, 0.0, 0.0))   # outside it
    controller.update(tilted, np.array([[0.0, 0.0, -1.0]]))
    np.testing.assert_array_equal(controller.attitude_integral[0, 0], frozen[0, 0])
    controller.reset()
    assert controller.attitude_integral is None
