"""Closed-loop PID flights along the SPEC §7 evaluation trajectories (sim.flight)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sim.controllers.pid import PIDController
from sim.dynamics import Model
from sim.flight import MocapNoise, fly, save_flight
from sim.trajectories import START_POSITION, TRAJECTORIES, Trajectory, steady_state_errors
from sim.vehicle import bundled_vehicle, load_vehicle

TRAJECTORY_NAMES = ("liftoff", "z", "square", "square_z")


@pytest.fixture(scope="module")
def thesis():
    return load_vehicle(bundled_vehicle("thesis"))


def pid_flight(vehicle, trajectory: str, **kwargs):
    return fly(Model.from_vehicle(vehicle), PIDController(vehicle), TRAJECTORIES[trajectory],
               **kwargs)


def test_the_evaluation_trajectories_are_those_of_spec_section_7():
    assert TRAJECTORIES["liftoff"].waypoints == ((0, 0, -1),)
    assert TRAJECTORIES["z"].waypoints == tuple((0, 0, -0.5 * i) for i in range(6))
    assert TRAJECTORIES["square"].waypoints == ((0.8, 0.8, -1.5), (-0.8, 0.8, -1.5),
                                                (-0.8, -0.8, -1.5), (0.8, -0.8, -1.5),
                                                (0.8, 0.8, -1.5))
    assert TRAJECTORIES["square_z"].waypoints == ((0.8, 0.8, -1.8), (-0.8, 0.8, -1.5),
                                                  (-0.8, -0.8, -0.4), (0.8, -0.8, -0.8),
                                                  (0.8, 0.8, -1.0))
    assert all(t.segment_s == 20.0 for t in TRAJECTORIES.values())
    assert START_POSITION == (0.0, 0.0, -0.02)


@pytest.mark.parametrize("trajectory", TRAJECTORY_NAMES)
def test_pid_flies_each_trajectory_with_the_thesis_vehicle_under_1_cm_steady_state_error(
        thesis, trajectory):
    flight = pid_flight(thesis, trajectory)
    errors = flight.steady_state_errors()
    assert flight.completed
    assert len(flight.t) == round(TRAJECTORIES[trajectory].duration_s / 0.02)
    assert not np.isnan(errors).any()
    assert errors.max() < 0.01, errors


@pytest.mark.parametrize("trajectory", TRAJECTORY_NAMES)
def test_pid_flies_each_trajectory_with_mocap_noise_under_2_cm_steady_state_error(
        thesis, trajectory):
    flight = pid_flight(thesis, trajectory, mocap_noise=MocapNoise())
    errors = flight.steady_state_errors()
    assert flight.completed
    assert not np.isnan(errors).any()
    assert errors.max() < 0.02, errors
    # The noise really reached the controller's input.
    assert np.abs(flight.measured_position - flight.state[:, 0:3]).max() > 1e-4


def test_pid_flies_square_z_with_the_crazyflie_vehicle():
    crazyflie = load_vehicle(bundled_vehicle("crazyflie21"))
    flight = pid_flight(crazyflie, "square_z")
    assert flight.completed
    assert flight.steady_state_errors().max() < 0.01
    assert flight.command.min() >= 0 and flight.command.max() <= 65535


@pytest.mark.parametrize("effect, params", [("thrust_gain", {"k": 0.9}),
                                            ("motor_lag", {"tau_s": 0.03})])
def test_pid_still_completes_liftoff_on_a_vehicle_with_an_effect(thesis, effect, params):
    vehicle = dataclasses.replace(thesis, effects=thesis.effects.with_effect(effect, **params))
    model = Model.from_vehicle(vehicle)
    flight = fly(model, PIDController(vehicle), TRAJECTORIES["liftoff"])
    assert flight.completed
    assert flight.state.shape[1] == model.dim
    altitude = -flight.state[-50:, 2]
    assert altitude.min() > 0.1                  # it left the floor and stays up


def test_the_integral_removes_the_steady_state_error_of_a_10_percent_thrust_deficit(thesis):
    vehicle = dataclasses.replace(thesis, effects=thesis.effects.with_effect("thrust_gain", k=0.9))
    flight = fly(Model.from_vehicle(vehicle), PIDController(vehicle), TRAJECTORIES["liftoff"])
    assert flight.steady_state_errors().max() < 0.02


def saved_csv(flight, thesis, path) -> tuple[str, dict]:
    save_flight(flight, path, Model.from_vehicle(thesis), "pid")
    sidecar = json.loads(path.with_suffix(".json").read_text())
    sidecar.pop("start_time_unix")
    return path.read_text(), sidecar


def test_the_same_seed_gives_identical_logs(thesis, tmp_path):
    a = pid_flight(thesis, "liftoff", seed=7, mocap_noise=MocapNoise())
    b = pid_flight(thesis, "liftoff", seed=7, mocap_noise=MocapNoise())
    assert saved_csv(a, thesis, tmp_path / "a.csv") == saved_csv(b, thesis, tmp_path / "b.csv")


def test_different_seeds_with_noise_give_different_logs(thesis, tmp_path):
    a = pid_flight(thesis, "liftoff", seed=7, mocap_noise=MocapNoise())
    b = pid_flight(thesis, "liftoff", seed=8, mocap_noise=MocapNoise())
    assert not np.array_equal(a.measured_position, b.measured_position)
    assert not np.array_equal(a.command, b.command)
    csv_a, _ = saved_csv(a, thesis, tmp_path / "a.csv")
    csv_b, _ = saved_csv(b, thesis, tmp_path / "b.csv")
    assert csv_a != csv_b


def test_without_noise_the_seed_does_not_change_the_flight(thesis):
    a = pid_flight(thesis, "liftoff", seed=7)
    b = pid_flight(thesis, "liftoff", seed=8)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.command, b.command)


# A hand-made track: two waypoints held 2 s each, samples every 0.5 s.
TRACK = Trajectory("hand", ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)), segment_s=2.0)
TRACK_T = np.arange(8) * 0.5                       # 0.0 ... 3.5
TRACK_POS = np.array([
    [9, 9, 9], [9, 9, 9],                          # t 0.0, 0.5: outside the last second
    [0.3, 0.4, 0.0], [0.0, 0.0, 0.2],              # t 1.0, 1.5: distances 0.5 and 0.2
    [5, 5, 5], [5, 5, 5],                          # t 2.0, 2.5
    [1.0, 0.6, 0.8], [1.1, 0.0, 0.0],              # t 3.0, 3.5: distances 1.0 and 0.1
])


def test_steady_state_errors_of_a_hand_made_track_are_the_mean_distance_over_the_last_second():
    errors = steady_state_errors(TRACK_T, TRACK_POS, TRACK)
    np.testing.assert_allclose(errors, [(0.5 + 0.2) / 2, (1.0 + 0.1) / 2], rtol=1e-12)


def test_steady_state_error_is_nan_for_a_waypoint_whose_last_second_was_not_reached():
    ended_early = TRACK_T <= 2.5                   # the flight stopped at t = 2.5
    errors = steady_state_errors(TRACK_T[ended_early], TRACK_POS[ended_early], TRACK)
    assert errors[0] == pytest.approx(0.35)
    assert np.isnan(errors[1])


@pytest.mark.parametrize("period", [0.0, -0.02, float("inf"), float("nan"), 100.0])
def test_a_control_period_that_cannot_fly_the_trajectory_is_refused(thesis, period):
    model = Model.from_vehicle(thesis)
    with pytest.raises(ValueError, match="period_s"):
        fly(model, PIDController(thesis), TRAJECTORIES["liftoff"], period_s=period)
