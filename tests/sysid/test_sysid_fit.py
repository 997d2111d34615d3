"""Step 2 of system identification: `sysid.fit` and `quad sysid fit` (thesis §5.2.2-5.3)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sim.controllers.pid import PIDController
from sim.dynamics import Model
from sim.flight import MocapNoise, fly, save_flight
from sim.flightlog import read_log
from sim.trajectories import TRAJECTORIES, Trajectory
from sim.vehicle import bundled_vehicle, load_vehicle, save_vehicle
from sysid.fit import FitConfig, cut_windows, fit, resolve_parameter
from tools.cli import main

# The thesis' check (§5.2.2): a 3D step of the PID baseline from (0, 0, 0) to (1, 1, 1) m,
# here NED (1, 1, -1), held for 20 s.
STEP_3D = Trajectory("step_3d", ((1.0, 1.0, -1.0),), segment_s=20.0)


@pytest.fixture(scope="module")
def truth():
    return load_vehicle(bundled_vehicle("thesis"))


def flown_log(tmp_path, vehicle, trajectory=STEP_3D, start=(0.0, 0.0, 0.0), name="flight.csv", **options):
    flight = fly(Model.from_vehicle(vehicle), PIDController(vehicle), trajectory, start=start, **options)
    assert flight.completed
    path = tmp_path / name
    save_flight(flight, path, Model.from_vehicle(vehicle), "pid")
    return read_log(path)


def tenfold_roll_pitch_inertia(vehicle):
    ixx, iyy, izz = vehicle.inertia_kgm2
    return dataclasses.replace(vehicle, inertia_kgm2=(10 * ixx, 10 * iyy, izz))


def relative_errors(result, vehicle):
    true = dict(zip(("ixx", "iyy", "izz"), vehicle.inertia_kgm2))
    return {p.name: p.estimate / true[p.name] - 1 for p in result.parameters}


def test_ixx_and_iyy_started_tenfold_are_recovered_within_half_a_percent(tmp_path, truth):
    log = flown_log(tmp_path, truth)
    result = fit([log], tenfold_roll_pitch_inertia(truth), ["ixx", "iyy"])
    errors = relative_errors(result, truth)
    assert abs(errors["ixx"]) < 0.005 and abs(errors["iyy"]) < 0.005
    assert all(p.identifiable for p in result.parameters)
    assert result.cost_after < 1e-6 * result.cost_before
    assert result.vehicle.inertia_kgm2[:2] == pytest.approx(truth.inertia_kgm2[:2], rel=0.005)


def test_with_mocap_noise_and_five_percent_lost_frames_they_are_recovered_within_two_percent(tmp_path, truth):
    log = flown_log(tmp_path, truth, mocap_noise=MocapNoise(), drop_frames=0.05, seed=2)
    assert len(log) < 0.97 * STEP_3D.duration_s / 0.02   # frames were lost
    result = fit([log], tenfold_roll_pitch_inertia(truth), ["ixx", "iyy"])
    errors = relative_errors(result, truth)
    assert abs(errors["ixx"]) < 0.02 and abs(errors["iyy"]) < 0.02
    for p in result.parameters:   # the reported uncertainty is honest: the truth within 4 σ
        assert abs(p.estimate - truth.inertia_kgm2[("ixx", "iyy").index(p.name)]) < 4 * p.standard_error
        assert 0 < p.standard_error < 0.02 * p.estimate
    # the pose residual after the fit is at the noise floor (σ√3 per sample, 3 axes)
    assert result.rmse_after["pos_rmse_m"] < 1.3 * np.sqrt(3) * 0.5e-3
    assert result.rmse_after["att_rmse_rad"] < 1.3 * np.sqrt(3) * np.deg2rad(0.2)


def test_mass_and_thrust_coefficient_in_vertical_flight_are_reported_not_identifiable(tmp_path, truth):
    vertical = Trajectory("up_down", ((0.0, 0.0, -1.0), (0.0, 0.0, -1.6)), segment_s=5.0)
    log = flown_log(tmp_path, truth, trajectory=vertical, start=(0.0, 0.0, -0.5))
    start = dataclasses.replace(truth, mass_kg=1.1 * truth.mass_kg)
    # 10 % off needs no warm-up on short windows (they are for a start far off, as tenfold inertia)
    result = fit([log], start, ["mass", "thrust_coeff"], FitConfig(warmup_windows_s=()))
    for p in result.parameters:
        assert not p.identifiable
        assert "correlated with" in p.note
    assert 0.98 < abs(result.correlation[0, 1]) <= 1.0           # a correlation, not ±1.8e308
    # neither is changed in the fitted vehicle: the data only fix their ratio
    assert result.vehicle.mass_kg == start.mass_kg
    assert result.vehicle.actuator.thrust_coeff == start.actuator.thrust_coeff
    fitted = {p.name: p.estimate for p in result.parameters}
    assert fitted["thrust_coeff"] / fitted["mass"] == pytest.approx(
        truth.actuator.thrust_coeff / truth.mass_kg, rel=1e-3)


def test_an_effect_parameter_is_fitted_by_its_catalogue_name(tmp_path, truth):
    lagged = dataclasses.replace(truth, effects=truth.effects.with_effect("motor_lag", tau_s=0.05))
    log = flown_log(tmp_path, lagged, trajectory=TRAJECTORIES["square_z"], start=(0.0, 0.0, -0.02))
    start = dataclasses.replace(truth, effects=truth.effects.with_effect("motor_lag", tau_s=0.02))
    result = fit([log], start, ["motor_lag.tau_s"], FitConfig(window_s=1.0, warmup_windows_s=()))
    assert result.vehicle.effects.motor_lag.tau_s == pytest.approx(0.05, rel=1e-3)


def test_windows_skip_the_floor_and_hold_the_command_over_a_lost_frame(tmp_path, truth):
    log = flown_log(tmp_path, truth, drop_frames=0.1, seed=4)
    windows = cut_windows([log], Model.from_vehicle(truth), FitConfig(), 1.0)
    assert (-windows.start_pose[:, 2] >= 0.1).all()
    assert (-windows.measured_pos[windows.mask][:, 2] >= 0.1).all()
    assert not windows.mask.all()              # lost frames are steps without a measurement
    held = windows.commands[:, 1:][~windows.mask[:, :-1]]
    before = windows.commands[:, :-1][~windows.mask[:, :-1]]
    np.testing.assert_array_equal(held, before)   # ... over which the last command is held


def test_unknown_parameters_are_refused_with_the_known_ones_named(truth):
    with pytest.raises(ValueError, match="known parameters are ixx, iyy"):
        resolve_parameter("wingspan", truth)
    with pytest.raises(ValueError, match="only where"):
        resolve_parameter("motor_lag.tau_s", truth)          # the vehicle has no motor lag
    crazyflie = load_vehicle(bundled_vehicle("crazyflie21"))
    with pytest.raises(ValueError, match="thrust_poly"):
        resolve_parameter("thrust_coeff", crazyflie)


def test_quad_sysid_fit_writes_the_fitted_vehicle_its_report_and_plots(tmp_path, truth, capsys):
    log = flown_log(tmp_path, truth, trajectory=Trajectory("short", ((1.0, 1.0, -1.0),), segment_s=8.0))
    start = tmp_path / "start.yaml"
    save_vehicle(tenfold_roll_pitch_inertia(truth), start)
    out = tmp_path / "fit" / "fitted.yaml"
    code = main(["sysid", "fit", str(log.path), "--vehicle", str(start), "--free", "ixx,iyy",
                 "--out", str(out), "--plots", str(tmp_path / "plots")])
    assert code == 0
    fitted = load_vehicle(out)
    assert fitted.inertia_kgm2[:2] == pytest.approx(truth.inertia_kgm2[:2], rel=0.005)
    report = json.loads(out.with_suffix(".json").read_text())
    assert set(report["parameters"]) == {"ixx", "iyy"}
    assert report["cost_after"] < report["cost_before"]
    assert report["iterations"] > 0 and report["wall_s"] > 0
    assert (tmp_path / "plots" / "flight_fit_position.png").stat().st_size > 10_000
    assert (tmp_path / "plots" / "flight_fit_attitude.png").stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "ixx" in printed and "identified" in printed and "cost" in printed


def test_quad_sysid_fit_names_a_bad_parameter(tmp_path, truth, capsys):
    log = flown_log(tmp_path, truth, trajectory=Trajectory("short", ((0.0, 0.0, -1.0),), segment_s=4.0))
    code = main(["sysid", "fit", str(log.path), "--vehicle", str(bundled_vehicle("thesis")),
                 "--free", "ixx,colour", "--out", str(tmp_path / "x.yaml")])
    assert code == 2
    assert "'colour'" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["flight.yaml", "flight.csv", "flight.json"])
def test_quad_sysid_fit_refuses_an_out_that_would_overwrite_a_log_or_its_sidecar(tmp_path, truth, capsys,
                                                                                name):
    """--out flight.yaml writes its report to flight.json: the sidecar of flight.csv."""
    log = flown_log(tmp_path, truth, trajectory=Trajectory("short", ((0.0, 0.0, -1.0),), segment_s=4.0))
    flight = tmp_path / "flight.csv"
    log.path.rename(flight)
    log.path.with_suffix(".json").rename(flight.with_suffix(".json"))
    before = flight.read_bytes(), flight.with_suffix(".json").read_bytes()
    code = main(["sysid", "fit", str(flight), "--vehicle", str(bundled_vehicle("thesis")), "--free", "ixx",
                 "--out", str(tmp_path / name)])
    assert code == 2 and "overwrite" in capsys.readouterr().err
    assert (flight.read_bytes(), flight.with_suffix(".json").read_bytes()) == before


@pytest.mark.parametrize("window, bound", [("nan", "10"), ("2", "nan"), ("inf", "10")])
def test_quad_sysid_fit_refuses_a_window_or_bound_that_is_not_a_number(tmp_path, truth, capsys, window,
                                                                       bound):
    log = flown_log(tmp_path, truth, trajectory=Trajectory("short", ((0.0, 0.0, -1.0),), segment_s=4.0))
    code = main(["sysid", "fit", str(log.path), "--vehicle", str(bundled_vehicle("thesis")), "--free", "ixx",
                 "--window", window, "--bound", bound, "--out", str(tmp_path / "x.yaml")])
    assert code == 2 and "--window must be positive" in capsys.readouterr().err
