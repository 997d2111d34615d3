"""The failsafes that fly (firmware_py.landing, firmware_py.supervisor): the land failsafe on the
predicted state, tumble detection, ground-station silence.

The closed loops here are the runtime's own parts on the simulator's physics, in process: the
true vehicle stepped by `sim.dynamics.step`, its poses (with noise) through the runtime's
`PoseEstimator`, the `Supervisor` deciding, the PID of `policy: pid` flying when it may, and the
commands of each tick fed back as the next tick's `motors`, as the loop does.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation.estimator import PoseEstimator, PoseSample, StateEstimate
from firmware_py.config import default_config
from firmware_py.landing import LANDED_ALTITUDE_M, velocity_target
from firmware_py.runtime import PidController
from firmware_py.supervisor import Mode, Supervisor
from sim import rotations
from sim.dynamics import Model, step
from sim.state import POS, QUAT, initial_state
from sim.vehicle import bundled_vehicle, load_vehicle, parse_vehicle
from wire.messages import Command

PERIOD = 0.02


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(bundled_vehicle("thesis"))


def fly(vehicle, config, *, seconds, targets, pose_lost=(), heard=lambda t: True, true_vehicle=None,
        start=(0.0, 0.0, 0.0), seed=0, residual=True):
    """A flight in process: arm at t = 0, PID on the estimate, poses missing within `pose_lost`
    intervals; returns (supervisor, time [s], true states [T, 13], modes). `residual`: the landing
    carries on the estimator's model residual (`PoseEstimator.model_residual`), as the runtime."""
    rng = np.random.default_rng(seed)
    model = Model.from_vehicle(true_vehicle or vehicle, PERIOD)
    state = initial_state(1, position=start)
    estimator = PoseEstimator(config.estimator, vehicle)
    sup = Supervisor(config, vehicle, PERIOD)
    if residual:                                              # as the runtime wires them
        sup.landing.residual = estimator.model_residual
    pid = PidController(vehicle, PERIOD)
    omega = np.zeros(4)
    times, states, modes = [], [], []
    previous = None
    for k in range(int(round(seconds / PERIOD))):
        t = k * PERIOD
        sample = None
        if not any(a <= t < b for a, b in pose_lost):
            q = rotations.normalize(state[0, QUAT] + rng.normal(0.0, 0.0017, 4))
            sample = PoseSample(int(t * 1e9), k, state[0, POS] + rng.normal(0.0, 0.0005, 3), q, t)
        estimate = estimator.update(sample, t)
        decision = sup.update(t, estimate, [Command.ARM] if k == 0 else [], motors=omega,
                              ground_heard=heard(t))
        if previous is Mode.FAILSAFE and decision.mode is Mode.FLYING:
            pid.resume()                                     # as the flight loop does
        previous = decision.mode
        if decision.run_policy:
            pid.observe(estimate, np.array(targets(t)))
            omega = pid.act()
        elif decision.override is not None:
            omega = np.array(decision.override, dtype=float)
        else:
            omega = np.zeros(4)
        estimator.command_sent(t, omega)
        times.append(t)
        states.append(state[0, :13].copy())
        modes.append(decision.mode)
        state = step(model, state, omega.reshape(1, 4), PERIOD)
    return sup, np.array(times), np.array(states), modes


def transit(t: float):
    """Up to 1 m, then 1 m north from t = 4 s."""
    return (0.0, 0.0, -1.0) if t < 4.0 else (1.0, 0.0, -1.0)


def test_a_long_pose_loss_mid_transit_lands_level_and_ends_disarmed_upright_on_the_floor(vehicle):
    """The pose goes at t = 4.6 s, mid-way through a 1 m transit (moving at ~0.7 m/s), and never
    returns: the landing brakes, holds level and sinks on its own prediction; the motors go off
    on the predicted touchdown. The true vehicle is 5 % heavier than the model believes. The
    estimator predicts with the vehicle model (`estimator.prediction: vehicle`), so the PID's
    half second on the prediction before the failsafe does not throw the vehicle about first."""
    heavier = load_vehicle(bundled_vehicle("thesis"))
    heavier = type(heavier)(**{**heavier.__dict__, "mass_kg": heavier.mass_kg * 1.05})
    config = default_config(failsafe={"action": "land", "resume_after_s": None},
                            estimator={"prediction": "vehicle"})
    sup, t, states, modes = fly(vehicle, config, seconds=14.0, targets=transit, pose_lost=[(4.6, 99.0)],
                                true_vehicle=heavier)
    lost = t >= 4.6
    speed_at_loss = np.linalg.norm(states[np.searchsorted(t, 4.6), 3:6])
    assert speed_at_loss > 0.3                                              # really mid-transit
    tilt = rotations.tilt(states[:, QUAT])
    assert tilt[lost].max() < math.radians(30)
    assert [(tr.from_mode, tr.to_mode) for tr in sup.transitions][-2:] == [
        (Mode.FLYING, Mode.FAILSAFE), (Mode.FAILSAFE, Mode.DISARMED)]
    assert sup.transitions[-1].reason == "touchdown on the predicted state: motors off"
    assert modes[-1] is Mode.DISARMED
    assert states[-1, 2] > -LANDED_ALTITUDE_M and tilt[-1] < math.radians(5)   # upright on the floor
    sink = states[lost, 5]               # body w ≈ the sink rate while level: 0.7 m/s believed, the
    assert sink.max() < 1.3              # 5 % of weight the model does not know adds 0.5 m/s
    assert np.linalg.norm(states[-1, :2] - states[lost][0, :2]) < 1.5         # drift of a blind landing


def test_a_blind_landing_carries_on_the_torque_of_a_weak_motor_that_the_poses_showed(vehicle):
    """Motor 1 at 86 %, unknown to the vehicle file; the pose goes for good in a hover. The
    estimator's vehicle model has been missing the weak motor's torque, which the filter
    carries as a residual angular acceleration: the landing's prediction takes it on, and the
    vehicle comes down without turning over. Without it the prediction forgets the torque the
    moment the poses stop and the landing rolls the vehicle over."""
    weak = parse_vehicle(vehicle.to_mapping() | {"effects": {"motor_gains": {"k": [0.86, 1.0, 1.0, 1.0]}}},
                         "<weak motor>")
    config = default_config(failsafe={"action": "land", "resume_after_s": None},
                            estimator={"prediction": "vehicle"})
    hover = lambda t: (0.0, 0.0, -1.0)                        # noqa: E731
    for seed in (0, 1):
        tilts = {}
        for residual in (True, False):
            sup, t, states, modes = fly(vehicle, config, seconds=11.0, targets=hover, pose_lost=[(8.0, 99.0)],
                                        true_vehicle=weak, seed=seed, residual=residual)
            tilts[residual] = math.degrees(rotations.tilt(states[t >= 8.0, QUAT]).max())
        assert tilts[True] < 80.0 < 100.0 < tilts[False], (seed, tilts)


def test_a_pose_back_in_the_landing_resumes_the_flight_and_the_vehicle_returns_to_its_set_point(vehicle):
    """1.0 s without a pose mid-transit: failsafe at 0.5 s, landing, the pose back at 1.0 s,
    flight resumed resume_after_s later; tilt never above 30°, at the set-point 6 s later."""
    config = default_config(estimator={"prediction": "vehicle"})
    sup, t, states, modes = fly(vehicle, config, seconds=11.6, targets=transit, pose_lost=[(4.6, 5.6)])
    tilt = rotations.tilt(states[:, QUAT])
    assert tilt[t >= 4.6].max() < math.radians(30)
    changes = [(tr.from_mode, tr.to_mode, tr.reason) for tr in sup.transitions][-2:]
    assert changes[0][:2] == (Mode.FLYING, Mode.FAILSAFE)
    assert changes[1] == (Mode.FAILSAFE, Mode.FLYING, "pose back for 0.5 s: flight resumed")
    assert np.linalg.norm(states[-1, POS] - np.array(transit(t[-1]))) < 0.10      # measured 0.065 m


def test_a_tumble_turns_the_motors_off_terminated_with_the_reason(vehicle):
    """Tilted 70° for longer than tumble.tilt_s (the instant attitude limit, 1.2 rad, moved out
    of the way) terminates; upside down terminates after tumble.upside_down_s."""
    config = default_config(attitude_limit_rad=3.0)
    sup = Supervisor(config, vehicle, PERIOD)
    level = StateEstimate(0.0, np.array([0.0, 0.0, 0.0]), rotations.from_euler(0, 0, 0), np.zeros(3),
                          np.zeros(3), np.zeros(3), np.zeros(3), 0.0, True)
    sup.update(0.0, level, [Command.ARM], ground_heard=True)
    sup.update(PERIOD, level, ground_heard=True)
    assert sup.mode is Mode.FLYING

    def tilted(t, roll):
        return StateEstimate(t, np.array([0.0, 0.0, -1.0]), rotations.from_euler(roll, 0, 0),
                             np.array([roll, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3), 0.0, True)

    k0 = 2
    modes = [sup.update(k * PERIOD, tilted(k * PERIOD, math.radians(70)), ground_heard=True).mode
             for k in range(k0, k0 + 60)]
    first = modes.index(Mode.TERMINATED)
    assert first * PERIOD == pytest.approx(1.0)
    assert sup.transitions[-1].reason == "tumbled: 70° of tilt for 1.00 s (limit 60° for 1.0 s)"

    sup = Supervisor(config, vehicle, PERIOD)
    sup.update(0.0, level, [Command.ARM], ground_heard=True)
    sup.update(PERIOD, level, ground_heard=True)
    modes = [sup.update(k * PERIOD, tilted(k * PERIOD, math.radians(170)), ground_heard=True).mode
             for k in range(k0, k0 + 10)]
    assert modes.index(Mode.TERMINATED) * PERIOD == pytest.approx(0.1)
    assert sup.transitions[-1].reason.startswith("tumbled: upside down, 170° of tilt for 0.10 s")


def test_a_silent_ground_station_lands_the_vehicle(vehicle):
    """Nothing heard from the ground after t = 3 s: after ground_timeout_s (2 s here) FLYING →
    FAILSAFE, a flown landing with the pose at hand, motors off when landed."""
    config = default_config(ground_timeout_s=2.0)
    sup, t, states, modes = fly(vehicle, config, seconds=10.0, targets=lambda t: (0.0, 0.0, -1.0),
                                heard=lambda t: t < 3.0)
    changes = [(tr.t, tr.from_mode, tr.to_mode, tr.reason) for tr in sup.transitions
               if tr.from_mode != tr.to_mode]
    silent = changes[2]
    assert silent[1:3] == (Mode.FLYING, Mode.FAILSAFE) and 5.0 - PERIOD - 1e-9 <= silent[0] <= 5.0 + PERIOD
    assert silent[3] == "ground station silent for 2.0 s (limit 2.0 s): landing"
    assert changes[3][1:] == (Mode.FAILSAFE, Mode.DISARMED, "landed: motors off")
    assert states[-1, 2] > -LANDED_ALTITUDE_M and rotations.tilt(states[-1, QUAT]) < math.radians(5)
    heard_always = fly(vehicle, config, seconds=8.0, targets=lambda t: (0.0, 0.0, -1.0))[3]
    assert set(heard_always[2:]) == {Mode.FLYING}                   # a ground that speaks: no landing


def test_the_velocity_target_turns_the_pid_position_law_into_a_velocity_loop(vehicle):
    from sim.controllers.pid import PIDConfig, PIDController

    pid = PIDController(vehicle, PIDConfig.on_estimate(PERIOD, position_ki=0.0))
    position, velocity_set = np.array([[1.0, 2.0, -1.0]]), np.array([[0.0, 0.0, 0.4]])
    error = velocity_target(position, velocity_set, pid) - position
    np.testing.assert_allclose(pid.gains.pos_kp * error, pid.gains.pos_kd * velocity_set)
