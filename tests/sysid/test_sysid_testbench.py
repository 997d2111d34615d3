"""The testbench fit (sysid.testbench): ct, cτ and the PWM→Ω map against synthetic runs with a
known truth, the settling detection, the statistics, the files it writes and its errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from sim.errors import YamlLoader
from sim.vehicle import bundled_vehicle, load_vehicle, parse_vehicle
from sysid import testbench as tb

QUIET = {"noise_thrust_n": 0.0, "noise_torque_nm": 0.0, "noise_omega_rad_s": 0.0}
SEEDS = range(20)


def errors(fit, truth):
    return fit.thrust.estimate / truth.thrust_coeff - 1, fit.torque.estimate / truth.torque_coeff - 1


def test_ct_is_recovered_within_1_percent_at_the_default_noise_for_every_seed_tried(synthetic):
    for seed in SEEDS:
        run = synthetic(seed=seed)
        ct_error, _ = errors(tb.fit_testbench(run.bench), run)
        assert abs(ct_error) < 0.01, (seed, ct_error)


def test_ctau_is_recovered_within_1_percent_at_a_torque_noise_of_1_mnm_for_every_seed_tried(synthetic):
    for seed in SEEDS:
        run = synthetic(seed=seed, noise_torque_nm=0.001)
        ct_error, ctau_error = errors(tb.fit_testbench(run.bench), run)
        assert abs(ct_error) < 0.01 and abs(ctau_error) < 0.01, (seed, ct_error, ctau_error)


def test_at_the_default_torque_noise_ctau_has_a_0_7_percent_standard_error_and_stays_within_3_of_them(
        synthetic):
    for seed in SEEDS:
        run = synthetic(seed=seed)
        fit = tb.fit_testbench(run.bench)
        _, ctau_error = errors(fit, run)
        assert 0.005 < fit.torque.relative_standard_error < 0.009
        assert abs(ctau_error) < 3 * fit.torque.relative_standard_error, (seed, ctau_error)


def test_the_reported_standard_errors_match_the_spread_of_the_estimates_over_seeds(synthetic):
    rows = []
    for seed in range(100, 150):
        run = synthetic(seed=seed)
        fit = tb.fit_testbench(run.bench)
        rows.append((*errors(fit, run), fit.thrust.relative_standard_error,
                     fit.torque.relative_standard_error))
    ct_err, ctau_err, ct_se, ctau_se = np.array(rows).T
    assert 0.75 < np.std(ct_err) / np.mean(ct_se) < 1.3
    assert 0.75 < np.std(ctau_err) / np.mean(ctau_se) < 1.3


def test_the_pwm_map_is_recovered_within_1_5_rad_s_at_every_level_at_the_default_noise(synthetic):
    for seed in SEEDS:
        run = synthetic(seed=seed)
        fit = tb.fit_testbench(run.bench)
        assert fit.pwm_map.command == run.pwm_us
        assert np.max(np.abs(np.array(fit.pwm_map.omega_rad_s) - run.omega_rad_s)) < 1.5, seed


def test_without_noise_ct_ctau_and_the_map_are_recovered_to_1e_4_and_0_1_rad_s(synthetic):
    run = synthetic(**QUIET)
    fit = tb.fit_testbench(run.bench)
    assert max(abs(e) for e in errors(fit, run)) < 1e-4
    assert np.max(np.abs(np.array(fit.pwm_map.omega_rad_s) - run.omega_rad_s)) < 0.1


def test_keeping_the_settling_samples_biases_ct_and_dropping_them_removes_the_bias(synthetic):
    run = synthetic(**QUIET)
    kept, _ = errors(tb.fit_testbench(run.bench, settle_s=0.0), run)
    dropped, _ = errors(tb.fit_testbench(run.bench), run)
    assert kept < -0.001                     # the tachometer and the load cell disagree while Ω moves
    assert abs(dropped) < 1e-4


def test_the_detected_settling_time_is_where_a_first_order_motor_is_within_1_percent_of_its_step(
        synthetic):
    for tau in (0.05, 0.1):
        fit = tb.fit_testbench(synthetic(tau_s=tau, **QUIET).bench)
        expected = tau * np.log(100)         # noise-free: the band is 1 % of the step
        for step in fit.steps:
            assert expected - 0.02 <= step.settle_s <= expected + 0.04, (tau, step)


def test_the_settling_band_widens_with_the_rotor_speed_noise(synthetic):
    quiet = tb.fit_testbench(synthetic(**QUIET).bench)
    noisy = tb.fit_testbench(synthetic(seed=3).bench)      # 3 σ = 6 rad/s > 1 % of a step
    assert np.mean([s.settle_s for s in noisy.steps]) < np.mean([s.settle_s for s in quiet.steps])
    assert all(s.used for s in noisy.steps)


def test_a_fixed_settling_time_drops_the_samples_less_than_that_after_each_edge(synthetic):
    fit = tb.fit_testbench(synthetic(seed=1).bench, settle_s=0.3)
    assert [s.settled - s.start for s in fit.steps] == [15] * 10       # t − t_edge = 0, 0.02, …, 0.28
    assert fit.report()["samples"] == {"total": 500, "used": 350, "discarded": 150,
                                       "period_s": pytest.approx(0.02), "duration_s": pytest.approx(10.0)}


def test_step_edges_are_found_where_the_pwm_changes():
    pwm = np.array([1100, 1100, 1200, 1200, 1200, 1100, 1300])
    assert tb.find_steps(pwm) == [(0, 2), (2, 5), (5, 6), (6, 7)]


def test_the_fit_through_the_origin_is_eq_5_7_with_its_standard_errors_and_r_squared():
    rng = np.random.default_rng(0)
    x = np.linspace(1.0, 10.0, 200)
    y = 2.0 * x + rng.normal(0.0, 0.1, x.size)
    fit = tb.fit_through_origin(x, y)
    phi = x[:, None]
    assert fit.estimate == pytest.approx(np.linalg.solve(phi.T @ phi, phi.T @ y)[0], rel=1e-12)
    resid = y - fit.estimate * x
    assert fit.standard_error_classical == pytest.approx(np.sqrt(resid @ resid / 199 / (x @ x)))
    assert fit.standard_error == pytest.approx(fit.standard_error_classical, rel=0.2)
    assert fit.r_squared == pytest.approx(1 - resid @ resid / np.sum((y - y.mean()) ** 2))
    assert abs(fit.intercept_t) < 3 and fit.slope == pytest.approx(2.0, rel=0.01)


def test_a_load_cell_offset_shows_as_a_significant_intercept_and_a_warning(synthetic):
    run = synthetic(seed=2)
    b = run.bench
    shifted = dataclasses.replace(b, thrust_n=b.thrust_n + 0.3)
    fit = tb.fit_testbench(shifted)
    assert fit.thrust.intercept == pytest.approx(0.3, abs=0.05)
    assert fit.thrust.intercept_t > 3
    assert any("thrust" in w and "intercept" in w for w in fit.warnings)
    assert not any("thrust" in w for w in tb.fit_testbench(b).warnings)


def bench_from_levels(levels, omegas, per_step=20, source="<levels>"):
    """A noise-free run that sits at each given speed, no transients."""
    pwm = np.repeat(np.asarray(levels, dtype=float), per_step)
    omega = np.repeat(np.asarray(omegas, dtype=float), per_step)
    return tb.make_bench(np.arange(pwm.size) * 0.02, pwm, omega, 1.8e-5 * omega ** 2, 5e-8 * omega ** 2,
                         source=source)


def test_a_saturating_motor_gives_a_strictly_increasing_map_and_a_warning():
    fit = tb.fit_testbench(bench_from_levels([1100, 1200, 1300, 1400], [100.0, 300.0, 500.0, 499.0]))
    assert fit.pwm_map.command == (1100.0, 1200.0, 1300.0)
    assert fit.pwm_map.omega_rad_s == (100.0, 300.0, 499.5)
    assert any("does not increase" in w for w in fit.warnings)
    assert any("1400 µs" in w for w in fit.warnings)


def test_a_level_visited_twice_is_one_point_of_the_map_with_its_speeds_pooled():
    fit = tb.fit_testbench(bench_from_levels([1100, 1300, 1500, 1300], [100.0, 300.0, 500.0, 310.0]))
    assert fit.pwm_map.command == (1100.0, 1300.0, 1500.0)
    assert fit.pwm_map.omega_rad_s[1] == pytest.approx(305.0)


def test_the_actuator_block_loads_as_a_vehicles_rad_s_actuator_with_the_fitted_values(synthetic, tmp_path):
    fit = tb.fit_testbench(synthetic(seed=4).bench)
    block = yaml.load(tb.actuator_yaml(fit, "quad sysid testbench x.csv"), Loader=yaml.SafeLoader)
    data = load_vehicle(bundled_vehicle("thesis")).to_mapping() | block
    actuator = parse_vehicle(data, "<fitted>").actuator
    assert actuator.kind == "rad_s"
    assert actuator.thrust_coeff == pytest.approx(fit.thrust.estimate, rel=1e-6)
    assert actuator.torque_coeff == pytest.approx(fit.torque.estimate, rel=1e-6)
    assert (actuator.min, actuator.max) == (round(fit.omega_range[0], 1), round(fit.omega_range[1], 1))


def test_motor_calibration_yaml_has_exactly_the_agreed_keys_and_increasing_lists(synthetic, tmp_path):
    fit = tb.fit_testbench(synthetic(seed=5).bench)
    text = tb.motor_calibration_yaml(fit.pwm_map, "quad sysid testbench bench.csv")
    data = yaml.load(text, Loader=YamlLoader)
    assert list(data) == ["unit", "command", "omega_rad_s", "source"]
    assert data["unit"] == "pwm_us" and data["source"] == "quad sysid testbench bench.csv"
    assert data["command"] == list(range(1100, 2001, 100))
    assert all(isinstance(c, int) for c in data["command"])
    assert all(b > a for a, b in zip(data["omega_rad_s"], data["omega_rad_s"][1:]))
    path = tmp_path / "motor_calibration.yaml"
    path.write_text(text)
    assert tb.read_motor_calibration(path).omega_rad_s == pytest.approx(fit.pwm_map.omega_rad_s, abs=0.05)


def test_motor_calibration_yaml_is_read_by_the_drivers_loader_where_it_exists(synthetic, tmp_path):
    calibration = pytest.importorskip("drivers.calibration")
    fit = tb.fit_testbench(synthetic(seed=5).bench)
    path = tmp_path / "motor_calibration.yaml"
    path.write_text(tb.motor_calibration_yaml(fit.pwm_map, "quad sysid testbench bench.csv"))
    loaded = calibration.load_calibration(path)
    assert loaded.command == fit.pwm_map.command
    assert loaded.omega_rad_s == pytest.approx(fit.pwm_map.omega_rad_s, abs=0.05)


def test_a_written_run_reads_back_to_the_printed_precision(synthetic, tmp_path):
    run = synthetic(seed=6)
    back = tb.read_testbench(tb.write_testbench(run.bench, tmp_path / "bench.csv"))
    assert back.source == str(tmp_path / "bench.csv")
    np.testing.assert_array_equal(back.pwm_us, run.bench.pwm_us)
    np.testing.assert_allclose(back.omega_rad_s, run.bench.omega_rad_s, atol=5e-4)
    np.testing.assert_allclose(back.torque_nm, run.bench.torque_nm, atol=5e-8)


GOOD_HEADER = "t,pwm_us,omega_rad_s,thrust_n,torque_nm\n"


def rows(levels=(1100, 1200, 1300), per_step=10):
    out, k = [], 0
    for p in levels:
        for _ in range(per_step):
            w = (p - 1000) * 0.8
            out.append(f"{k * 0.02:.2f},{p},{w},{1.8e-5 * w * w},{5e-8 * w * w}\n")
            k += 1
    return out


@pytest.mark.parametrize("text, expected", [
    ("t,pwm_us,omega_rad_s,thrust_n\n" + "0,1100,100,0.2\n", "missing column(s) torque_nm"),
    ("", "is empty"),
    (GOOD_HEADER + "".join(rows(levels=(1100, 1200))), "only 2 PWM level(s)"),
    (GOOD_HEADER + "".join(rows()[:5] + ["0.04,1100,80,0.1,0.0001\n"] + rows()[6:]),
     "time is not strictly increasing: t = 0.08 s at sample 4 is followed by t = 0.04 s"),
    (GOOD_HEADER + "".join(rows()[:3] + ["0.06,1100,fast,0.1,0.0001\n"] + rows()[4:]),
     "data row 4, column omega_rad_s: 'fast' is not a number"),
    (GOOD_HEADER + "0,1100,100,0.2,nan\n" + "".join(rows()[1:]), "column torque_nm: sample 0 is nan"),
])
def test_a_bad_testbench_file_fails_naming_the_file_and_the_problem(tmp_path, text, expected):
    path = tmp_path / "bench.csv"
    path.write_text(text)
    with pytest.raises(tb.BenchError) as info:
        tb.fit_testbench(tb.read_testbench(path))
    assert str(info.value).startswith(f"{path}: ")
    assert expected in str(info.value)


def test_extra_columns_and_comment_lines_are_ignored(tmp_path):
    path = tmp_path / "bench.csv"
    path.write_text("# bench run 3\nvbat,t,pwm_us,omega_rad_s,thrust_n,torque_nm\n"
                    + "".join("16.0," + r for r in rows()))
    fit = tb.fit_testbench(tb.read_testbench(path))
    assert fit.thrust.estimate == pytest.approx(1.8e-5)
    assert fit.pwm_map.command == (1100.0, 1200.0, 1300.0)
