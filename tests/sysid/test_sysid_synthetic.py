"""The synthetic testbench (sysid.synthetic): the run it makes is the bench it documents."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.synthetic import THESIS_PWM_US, BenchConfig, make_testbench, steady_omega

QUIET = {"noise_thrust_n": 0.0, "noise_torque_nm": 0.0, "noise_omega_rad_s": 0.0}


def test_the_run_is_the_thesis_bench_ten_pwm_steps_of_one_second_at_50_hz(synthetic):
    b = synthetic().bench
    assert len(b) == 500
    np.testing.assert_allclose(np.diff(b.t), 0.02)
    assert tuple(np.unique(b.pwm_us)) == THESIS_PWM_US == tuple(range(1100, 2001, 100))
    assert all(np.all(b.pwm_us[50 * i:50 * (i + 1)] == 1100 + 100 * i) for i in range(10))


def test_the_pwm_to_omega_curve_runs_from_the_vehicles_min_to_max_speed_and_increases(actuator):
    pwm = np.linspace(1100, 2000, 91)
    omega = steady_omega(pwm, actuator.min, actuator.max)
    assert (omega[0], omega[-1]) == pytest.approx((100.0, 750.0))
    assert np.all(np.diff(omega) > 0)
    assert omega[45] > (100 + 750) / 2                         # slightly concave
    assert steady_omega(1550, 100, 750, curvature=0.0) == pytest.approx(425.0)   # κ = 0: affine


def test_without_noise_each_step_ends_at_the_curve_with_thrust_ct_omega2_and_torque_ctau_omega2(
        synthetic, actuator):
    run = synthetic(**QUIET)
    b = run.bench
    last = np.arange(49, 500, 50)
    np.testing.assert_allclose(b.omega_rad_s[last], run.omega_rad_s, rtol=1e-6)
    np.testing.assert_allclose(b.thrust_n[last], actuator.thrust_coeff * b.omega_rad_s[last] ** 2, rtol=1e-6)
    np.testing.assert_allclose(b.torque_nm[last], actuator.torque_coeff * b.omega_rad_s[last] ** 2, rtol=1e-6)


def test_the_motor_starts_at_rest_and_responds_to_a_step_as_a_first_order_lag(synthetic):
    run = synthetic(tau_s=0.05, loadcell_tau_s=0.0, **QUIET)
    b = run.bench
    assert b.omega_rad_s[0] == 0.0
    # the tachometer's mean over (t − 0.02, t] of 100 (1 − e^(−t/τ))
    t = b.t[1:10]
    expected = 100 * (1 - 0.05 / 0.02 * (np.exp(-(t - 0.02) / 0.05) - np.exp(-t / 0.05)))
    np.testing.assert_allclose(b.omega_rad_s[1:10], expected, rtol=2e-3)


def test_the_noise_has_the_asked_standard_deviations(synthetic):
    quiet, noisy = synthetic(**QUIET).bench, synthetic(seed=7).bench
    assert np.std(noisy.omega_rad_s - quiet.omega_rad_s) == pytest.approx(2.0, rel=0.1)
    assert np.std(noisy.thrust_n - quiet.thrust_n) == pytest.approx(0.05, rel=0.1)
    assert np.std(noisy.torque_nm - quiet.torque_nm) == pytest.approx(0.002, rel=0.1)


def test_the_same_seed_gives_the_same_run_and_another_seed_another(synthetic):
    a, b, c = synthetic(seed=3).bench, synthetic(seed=3).bench, synthetic(seed=4).bench
    np.testing.assert_array_equal(a.thrust_n, b.thrust_n)
    assert not np.array_equal(a.thrust_n, c.thrust_n)


@pytest.mark.parametrize("config, message", [
    ({"tau_s": -0.1}, "tau_s"),
    ({"noise_omega_rad_s": float("nan")}, "noise_omega_rad_s"),
    ({"curvature": 1.0}, "curvature"),
    ({"pwm_us": (1100, 1100)}, "pwm_us"),
    ({"step_s": 0.01, "rate_hz": 50.0}, "whole number of samples"),
])
def test_a_bad_bench_configuration_is_rejected_naming_the_setting(actuator, config, message):
    with pytest.raises(ValueError, match=message):
        make_testbench(actuator, BenchConfig(**config))
