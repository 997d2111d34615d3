"""Open-loop replay of a flight log through a model (sim.replay).

The measured flights are simulated PID flights of square_z (one nominal, one with
motion-capture noise), so the model they are replayed through is exactly the one that
flew them: what remains is the error of the start states estimated from the measured
poses, growing open loop.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim.controllers.pid import PIDController
from sim.dynamics import Model
from sim.flight import MocapNoise, fly, save_flight
from sim.flightlog import FlightLog, read_log
from sim.replay import local_derivative, refine_velocities, replay, state_from_measurement
from sim.state import RATE, VEL
from sim.trajectories import TRAJECTORIES
from sim.vehicle import bundled_vehicle, load_vehicle

SEGMENT_S = 20.0


@pytest.fixture(scope="module")
def thesis():
    return load_vehicle(bundled_vehicle("thesis"))


@pytest.fixture(scope="module")
def model(thesis):
    return Model.from_vehicle(thesis)


def simulated_log(thesis, model, folder, noise):
    flight = fly(model, PIDController(thesis), TRAJECTORIES["square_z"], mocap_noise=noise)
    assert flight.completed
    name = "square_z_noisy.csv" if noise else "square_z.csv"
    return read_log(save_flight(flight, folder / name, model, "pid"))


@pytest.fixture(scope="module")
def square_z_log(thesis, model, tmp_path_factory):
    return simulated_log(thesis, model, tmp_path_factory.mktemp("replay"), None)


@pytest.fixture(scope="module")
def noisy_log(thesis, model, tmp_path_factory):
    return simulated_log(thesis, model, tmp_path_factory.mktemp("replay_noisy"), MocapNoise())


def position_error(log, simulated) -> np.ndarray:
    return np.linalg.norm(log.position - np.column_stack([simulated[c] for c in "xyz"]), axis=1)


def part(log, t0: float, t1: float, drop=None) -> FlightLog:
    """The rows of `log` with t0 <= t < t1, less those where `drop(t)` holds."""
    keep = (log.t >= t0) & (log.t < t1)
    if drop is not None:
        keep &= ~drop(log.t)
    return FlightLog(log.path, {k: v[keep] for k, v in log.columns.items()}, log.sidecar)


def rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


@pytest.fixture(scope="module")
def replay_half_second(model, square_z_log):
    return replay(model, square_z_log, horizon_s=0.5)


@pytest.fixture(scope="module")
def noisy_replay_half_second(model, noisy_log):
    return replay(model, noisy_log, horizon_s=0.5)


def test_replay_of_a_nominal_flight_through_its_own_model_reproduces_it(square_z_log,
                                                                        replay_half_second):
    # Measured (starts fitted to the next 0.2 s of poses, the default): rms 3.6e-10 m,
    # max 1.9e-9 m over the 100 s.
    error = position_error(square_z_log, replay_half_second)
    assert error.max() < 1e-6


def test_replay_with_a_half_second_horizon_follows_a_noisy_measured_flight(noisy_log,
                                                                           noisy_replay_half_second):
    # Measured (MocapNoise, σ 0.5 mm and 0.2°): rms 1.8 mm, max 7.9 mm against the measured
    # positions.
    error = position_error(noisy_log, noisy_replay_half_second)
    assert rms(error) < 0.004
    assert error.max() < 0.02


def test_replay_from_differentiated_states_follows_away_from_waypoint_switches(model,
                                                                               square_z_log):
    # fit_window_s=0: the start states are only differentiated from the poses. Measured:
    # rms 2.3 mm, max 44 mm, from the re-start at t = 40 s, which lands on a waypoint switch
    # where the centred fit of the rates is biased by the jump in angular acceleration
    # (~0.25 rad/s); away from the half-seconds that start on a switch the largest error
    # is 0.31 mm.
    simulated = replay(model, square_z_log, horizon_s=0.5, fit_window_s=0.0)
    error = position_error(square_z_log, simulated)
    assert rms(error) < 0.005
    assert error.max() < 0.08
    away_from_switches = (square_z_log.t % SEGMENT_S) >= 0.5
    assert error[away_from_switches].max() < 0.001


def test_replay_restarts_from_the_measurement_every_horizon(square_z_log, replay_half_second):
    restarts = square_z_log.t[replay_half_second["restart"] == 1]
    np.testing.assert_allclose(restarts, np.arange(200) * 0.5, atol=1e-9)
    # At a re-start the simulated pose is the measured one.
    rows = np.flatnonzero(replay_half_second["restart"] == 1)
    for name in ("x", "y", "z", "qw", "qx", "qy", "qz"):
        np.testing.assert_allclose(replay_half_second[name][rows], square_z_log[name][rows],
                                   atol=1e-9, err_msg=name)


def test_replay_writes_the_log_schema_with_the_logged_commands(square_z_log, replay_half_second):
    for name in ("t", "m1", "m2", "m3", "m4"):
        np.testing.assert_array_equal(replay_half_second[name], square_z_log[name])
    for name in ("x", "y", "z", "qw", "qx", "qy", "qz", "u", "v", "w", "p", "q", "r", "restart"):
        assert replay_half_second[name].shape == square_z_log.t.shape, name


def test_replay_without_a_horizon_diverges_far_more_than_with_one(model, noisy_log,
                                                                  noisy_replay_half_second):
    # Measured on the noisy flight: open loop rms 46 m (9 cm after 2 s) against 1.8 mm.
    open_loop = replay(model, noisy_log)
    assert open_loop["restart"].sum() == 1
    open_rms = rms(position_error(noisy_log, open_loop))
    assert open_rms > 1.0
    assert open_rms > 100 * rms(position_error(noisy_log, noisy_replay_half_second))


def test_replay_from_differentiated_states_without_a_horizon_diverges(model, square_z_log):
    # Measured, nominal flight, fit_window_s=0: open loop rms 45 m against 2.3 mm.
    open_loop = replay(model, square_z_log, fit_window_s=0.0)
    with_horizon = replay(model, square_z_log, horizon_s=0.5, fit_window_s=0.0)
    open_rms = rms(position_error(square_z_log, open_loop))
    assert open_rms > 1.0
    assert open_rms > 100 * rms(position_error(square_z_log, with_horizon))


def test_replay_integrates_across_lost_frames(model, square_z_log):
    # Nine motion-capture frames lost 5 s into the second segment.
    gappy = part(square_z_log, 20.0, 30.0, drop=lambda t: (t > 25.0) & (t < 25.2))
    assert np.diff(gappy.t).max() == pytest.approx(0.2)
    simulated = replay(model, gappy, horizon_s=0.5)
    assert len(simulated["t"]) == len(gappy)
    error = position_error(gappy, simulated)
    after_gap = (gappy.t > 25.0) & (gappy.t < 26.0)
    assert error[after_gap].max() < 0.001                # measured 3.6e-5 m


def test_replay_refuses_a_vehicle_with_another_actuator_unit(square_z_log):
    crazyflie = load_vehicle(bundled_vehicle("crazyflie21"))   # PWM 0..65535, log in rad/s
    with pytest.raises(ValueError) as err:
        replay(Model.from_vehicle(crazyflie), part(square_z_log, 0.0, 2.0), horizon_s=0.5)
    message = str(err.value)
    assert "crazyflie21" in message
    assert "units" in message
    assert str(square_z_log.path) in message


def test_replay_refuses_a_pwm_log_on_the_rad_s_vehicle(model, tmp_path):
    crazyflie = load_vehicle(bundled_vehicle("crazyflie21"))
    cf_model = Model.from_vehicle(crazyflie)
    flight = fly(cf_model, PIDController(crazyflie), TRAJECTORIES["liftoff"])
    log = read_log(save_flight(flight, tmp_path / "cf.csv", cf_model, "pid"))
    with pytest.raises(ValueError, match=r"thesis-quad.*units"):
        replay(model, log)


def test_replay_rejects_a_non_positive_horizon(model, square_z_log):
    with pytest.raises(ValueError, match="horizon"):
        replay(model, square_z_log, horizon_s=0.0)


def quadratic(t):
    return 3.0 - 2.0 * t + 0.7 * t * t


def quadratic_slope(t):
    return -2.0 + 1.4 * t


UNEVEN_T = np.cumsum([0.0, 0.02, 0.021, 0.019, 0.1, 0.02, 0.035, 0.005, 0.02, 0.06])


@pytest.mark.parametrize("k", range(len(UNEVEN_T)))
def test_local_derivative_of_a_quadratic_is_exact_at_every_sample_with_uneven_spacing(k):
    t = UNEVEN_T + 7.0
    assert local_derivative(t, quadratic(t), k) == pytest.approx(quadratic_slope(t[k]),
                                                                 rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("k", [0, 1, 5, 8, 9])
def test_local_derivative_of_a_quadratic_is_exact_for_columns_of_values(k):
    t = UNEVEN_T
    values = np.column_stack([quadratic(t), -quadratic(t), 2 * t])
    np.testing.assert_allclose(local_derivative(t, values, k),
                               [quadratic_slope(t[k]), -quadratic_slope(t[k]), 2.0], rtol=1e-9,
                               atol=1e-9)


def test_local_derivative_of_two_samples_is_their_slope_and_of_one_an_error():
    t = np.array([1.0, 1.03])
    assert local_derivative(t, np.array([2.0, 2.06]), 1) == pytest.approx(2.0)
    with pytest.raises(ValueError):
        local_derivative(t[:1], np.array([2.0]), 0)


def smooth_rows(log) -> np.ndarray:
    """Rows 1 s to 4 s into each segment: moving fast, away from the waypoint switches."""
    phase = log.t % SEGMENT_S
    return np.flatnonzero((phase > 1.0) & (phase < 4.0))


def test_state_from_measurement_recovers_the_true_velocities_and_rates_in_smooth_flight(
        model, square_z_log):
    rows = smooth_rows(square_z_log)
    estimated = np.array([state_from_measurement(model, square_z_log, k)[0] for k in rows])
    true_velocity = square_z_log.stack(["u", "v", "w"])[rows]
    true_rates = square_z_log.stack(["p", "q", "r"])[rows]
    # The rows do exercise the estimator: up to 0.9 m/s and 0.16 rad/s.
    assert np.abs(true_velocity).max() > 0.5 and np.abs(true_rates).max() > 0.1
    # Measured: 3.7e-4 m/s and 2.6e-4 rad/s at most.
    np.testing.assert_allclose(estimated[:, VEL], true_velocity, rtol=0, atol=1e-3)
    np.testing.assert_allclose(estimated[:, RATE], true_rates, rtol=0, atol=1e-3)
    np.testing.assert_allclose(estimated[:, 0:3], square_z_log.position[rows], atol=1e-12)


def test_state_from_measurement_does_not_care_about_the_quaternion_sign(model, square_z_log):
    columns = dict(square_z_log.columns)
    for name in ("qw", "qx", "qy", "qz"):
        flipped = columns[name].copy()
        flipped[1::2] *= -1                              # q and -q: the same attitude
        columns[name] = flipped
    flipped_log = FlightLog(square_z_log.path, columns, square_z_log.sidecar)
    for k in smooth_rows(square_z_log)[::40]:
        a = state_from_measurement(model, square_z_log, k)[0]
        b = state_from_measurement(model, flipped_log, k)[0]
        np.testing.assert_allclose(b[RATE], a[RATE], atol=1e-12)
        np.testing.assert_allclose(b[VEL], a[VEL], atol=1e-12)


def test_state_from_measurement_starts_the_motor_state_from_the_command_with_motor_lag(
        thesis, square_z_log):
    lag = thesis.effects.with_effect("motor_lag", tau_s=0.03)
    lagged = dataclasses.replace(thesis, effects=lag)
    lag_model = Model.from_vehicle(lagged)
    state = state_from_measurement(lag_model, square_z_log, 100)
    assert state.shape == (1, 17)
    np.testing.assert_allclose(state[0, 13:17], square_z_log.motors[100])


@pytest.mark.parametrize("switch_s", [20.0, 40.0, 60.0, 80.0])
def test_refine_velocities_removes_the_bias_of_differentiation_at_a_waypoint_switch(
        model, square_z_log, switch_s):
    k = int(np.flatnonzero(np.isclose(square_z_log.t, switch_s))[0])
    true_rates = square_z_log.stack(["p", "q", "r"])[k]
    true_velocity = square_z_log.stack(["u", "v", "w"])[k]
    differentiated = state_from_measurement(model, square_z_log, k)
    # Measured: the centred fit is 0.20-0.25 rad/s off at the four switches ...
    assert np.abs(differentiated[0, RATE] - true_rates).max() > 0.1
    refined = refine_velocities(model, square_z_log, k, differentiated)
    # ... and the refined rates and velocities are within 3e-9 of the truth.
    np.testing.assert_allclose(refined[0, RATE], true_rates, rtol=0, atol=1e-6)
    np.testing.assert_allclose(refined[0, VEL], true_velocity, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(refined[0, 0:3], differentiated[0, 0:3])
