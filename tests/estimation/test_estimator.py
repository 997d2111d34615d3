"""The pose-only estimator (estimation.estimator): the issue's accuracy target on a simulated
square_z flight, steps, dropouts, prediction, frames and cost."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from estimation.estimator import EstimatorConfig, PoseEstimator, PoseSample, StateEstimate, singer_transition
from sim import rotations

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def sample(k: int, t: float, position, quaternion=LEVEL) -> PoseSample:
    return PoseSample(k * 10_000_000, k, np.asarray(position, float), np.asarray(quaternion, float), t, t)


def test_square_z_at_100_hz_with_noise_and_lost_frames_meets_the_issue_target(bench, square_z_flight):
    """σ 0.5 mm and 0.2°, 10 % frames lost, 50 Hz ticks seeing only the newest arrived pose."""
    assert square_z_flight.completed and 0.85 < square_z_flight.logged.mean() < 0.95
    run = bench.run_estimator(square_z_flight)
    vel_rmse, rate_rmse = run.rmse()
    assert np.all(vel_rmse <= 0.05), vel_rmse
    assert np.all(rate_rmse <= 0.1), rate_rmse
    assert run.validator.rejected_total == 0 and run.validator.dropped_frames > 500
    # the estimate is better than the noise it is built from: differences of consecutive poses
    t, pos = square_z_flight.t, square_z_flight.measured_position
    raw = np.diff(pos[::2], axis=0) / np.diff(t[::2])[:, None]
    true_world = np.einsum("nij,nj->ni", rotations.rotation_matrix(square_z_flight.state[::2, 6:10]),
                           square_z_flight.state[::2, 3:6])
    raw_rmse = np.sqrt(np.mean((raw - true_world[1:]) ** 2, axis=0))
    assert np.all(vel_rmse < 0.5 * raw_rmse)


def test_estimates_of_a_flight_are_deterministic(bench, square_z_flight):
    a, b = bench.run_estimator(square_z_flight, seed=4), bench.run_estimator(square_z_flight, seed=4)
    np.testing.assert_array_equal(a.velocity, b.velocity)
    np.testing.assert_array_equal(a.rates, b.rates)


def ramp_flight(estimator: PoseEstimator, speed: float, t_step: float, seconds: float, rng, gap=None):
    """Poses at 100 Hz of a vehicle at rest until t_step, then at `speed` m/s north; `gap`: (start, end)
    without poses. Returns tick times and estimates at 100 Hz."""
    out = []
    for k in range(int(seconds * 100)):
        t = 0.01 * k
        x = speed * max(0.0, t - t_step)
        new = None
        if gap is None or not gap[0] <= t < gap[1]:
            new = sample(k, t, (x + rng.normal(0, 5e-4), rng.normal(0, 5e-4), -1.0))
        out.append((t, x, estimator.update(new, t)))
    return out


def test_a_step_in_velocity_is_tracked_without_large_lag():
    estimates = ramp_flight(PoseEstimator(), 1.0, 1.0, 2.0, np.random.default_rng(0))
    u = {round(t, 2): e.velocity_body[0] for t, _, e in estimates}
    assert abs(u[0.99]) < 0.05                                           # at rest before
    assert u[1.08] > 0.8                                                 # 90 % within 80 ms
    assert all(abs(u[round(1.3 + 0.01 * k, 2)] - 1.0) < 0.05 for k in range(70))   # settled by 0.3 s


def test_during_a_dropout_the_prediction_follows_the_motion_and_the_estimate_recovers_after():
    estimates = ramp_flight(PoseEstimator(), 1.0, 0.2, 2.0, np.random.default_rng(1), gap=(1.0, 1.2))
    by_t = {round(t, 2): (x, e) for t, x, e in estimates}
    x_true, e = by_t[1.19]                                               # 0.2 s without a pose
    assert e.valid and e.age_s == pytest.approx(0.2, abs=0.011)
    assert abs(e.position[0] - x_true) < 0.01 and abs(e.velocity_body[0] - 1.0) < 0.05
    for t in (1.3, 1.5):
        assert abs(by_t[t][1].velocity_body[0] - 1.0) < 0.05 and by_t[t][1].age_s == 0.0


def test_beyond_max_predict_the_estimate_holds_still_and_is_not_valid():
    est = PoseEstimator(EstimatorConfig(max_predict_s=0.5))
    ramp_flight(est, 1.0, 0.0, 1.0, np.random.default_rng(2))
    at_limit, later = est.predict(0.99 + 0.5), est.predict(0.99 + 3.0)
    assert at_limit.valid and not later.valid and later.age_s == pytest.approx(3.0)
    np.testing.assert_array_equal(later.position, at_limit.position)
    assert 1.4 < at_limit.position[0] < 1.6                              # 0.99 m + 0.5 s at 1 m/s


def test_the_prediction_to_the_tick_compensates_the_latency_of_the_pose():
    """Poses 30 ms old at every tick: the estimate at the tick sits where the vehicle is now."""
    est = PoseEstimator()
    for k in range(200):
        t = 0.01 * k
        estimate = est.update(sample(k, t, (0.8 * t, -0.4 * t, -1.0)), t + 0.03)
    np.testing.assert_allclose(estimate.position, [0.8 * 2.02, -0.4 * 2.02, -1.0], atol=1e-4)
    np.testing.assert_allclose(estimate.velocity_ned, [0.8, -0.4, 0.0], atol=1e-3)
    assert estimate.age_s == pytest.approx(0.03)


def test_rates_of_a_constant_rotation_are_exact_and_body_velocities_are_in_the_body_frame():
    omega = np.array([0.3, -0.5, 1.0])
    angle = np.linalg.norm(omega) * 0.01
    turn = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * omega / np.linalg.norm(omega)])
    est = PoseEstimator()
    q = rotations.from_euler(0.1, -0.2, 0.5)
    for k in range(150):
        t = 0.01 * k
        estimate = est.update(sample(k, t, (0.5 * t, 0.0, -1.0), q), t)
        q = rotations.multiply(q, turn)                                  # q̇ = ½ q ⊗ (0, ω): body rates
    np.testing.assert_allclose(estimate.rates, omega, atol=1e-4)
    v_body = rotations.rotation_matrix(estimate.quaternion).T @ np.array([0.5, 0.0, 0.0])
    np.testing.assert_allclose(estimate.velocity_body, v_body, atol=1e-4)
    np.testing.assert_allclose(estimate.euler, rotations.to_euler(estimate.quaternion), atol=1e-12)


def test_a_vehicle_facing_east_flying_north_moves_to_its_left():
    est = PoseEstimator()
    east = rotations.from_euler(0.0, 0.0, math.pi / 2)
    for k in range(100):
        estimate = est.update(sample(k, 0.01 * k, (0.01 * k, 0.0, -1.0), east), 0.01 * k)
    np.testing.assert_allclose(estimate.velocity_body, [0.0, -1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(estimate.euler, [0.0, 0.0, math.pi / 2], atol=1e-9)


def test_before_the_first_pose_the_estimate_is_not_valid_and_holds_no_numbers():
    estimate = PoseEstimator().update(None, 1.0)
    assert not estimate.valid and estimate.age_s == math.inf
    assert np.isnan(estimate.position).all() and np.isnan(estimate.rates).all()
    assert len(estimate.row()) == len(StateEstimate.COLUMNS)


def test_a_single_pose_far_from_the_prediction_is_rejected_and_an_older_one_is_ignored():
    est = PoseEstimator()
    for k in range(50):
        est.update(sample(k, 0.01 * k, (0.0, 0.0, -1.0)), 0.01 * k)
    estimate = est.update(sample(50, 0.5, (2.0, 1.0, -1.5)), 0.5)
    assert est.gated_position == 1 and est.reinits == 0 and est.poses == 50
    np.testing.assert_allclose(estimate.position, [0.0, 0.0, -1.0], atol=1e-3)
    est.update(sample(10, 0.1, (0.0, 0.0, -1.0)), 0.51)
    assert est.stale == 1 and est.poses == 50


def test_a_pose_the_stream_was_re_seated_on_restarts_both_filters_keeping_the_motion():
    est = PoseEstimator()
    for k in range(100):
        est.update(sample(k, 0.01 * k, (0.5 * 0.01 * k, 0.0, -1.0)), 0.01 * k)
    moved = PoseSample(100 * 10_000_000, 100, np.array([0.8, 0.2, -1.0]), LEVEL, 1.0, 1.0, reseated=True)
    estimate = est.update(moved, 1.0)
    assert est.reinits == 1
    np.testing.assert_allclose(estimate.position, [0.8, 0.2, -1.0])
    np.testing.assert_allclose(estimate.velocity_ned, [0.5, 0.0, 0.0], atol=1e-3)


def test_the_singer_transition_becomes_constant_acceleration_for_a_long_time_constant():
    f02, f12, e = singer_transition(0.02, 1e6)
    assert f02 == pytest.approx(0.5 * 0.02**2, rel=1e-4) and f12 == pytest.approx(0.02, rel=1e-4)
    assert e == pytest.approx(1.0)


def test_an_update_costs_well_under_the_tick_budget():
    """CPU time, so that other jobs on the machine do not count."""
    est = PoseEstimator()
    samples = [sample(k, 0.01 * k, (0.3 * math.sin(0.01 * k), 0.0, -1.0),
                      rotations.from_euler(0.1 * math.sin(0.02 * k), 0.05, 0.3)) for k in range(3000)]
    start = time.process_time()
    for s in samples:
        est.update(s, s.t_measured_s + 0.004)
    per_update = (time.process_time() - start) / len(samples)
    assert per_update < 100e-6, f"{per_update * 1e6:.1f} µs per update"
