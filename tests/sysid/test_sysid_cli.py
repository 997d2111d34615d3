"""`quad sysid`: make-testbench → testbench end to end, inertia, help and errors (tools.sysid_cmd)."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re

import pytest
import yaml

from sim.vehicle import bundled_vehicle
from sysid.inertia import bundled_components
from tools.cli import main
from tools.sysid_cmd import SUBCOMMANDS

THESIS = str(bundled_vehicle("thesis"))


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """make-testbench (seed 1) then testbench with plots: (codes, stdout of the fit, folder)."""
    folder = tmp_path_factory.mktemp("sysid")
    bench = folder / "bench.csv"
    buffers = [io.StringIO(), io.StringIO()]
    with contextlib.redirect_stdout(buffers[0]):
        made = main(["sysid", "make-testbench", "--vehicle", THESIS, "--out", str(bench), "--seed", "1"])
    with contextlib.redirect_stdout(buffers[1]):
        code = main(["sysid", "testbench", str(bench), "--out", str(folder / "fit")])
    return (made, code), buffers[0].getvalue(), buffers[1].getvalue(), folder


def test_make_testbench_writes_the_csv_and_its_truth_sidecar(fitted):
    (made, _), made_out, _, folder = fitted
    assert made == 0
    assert (folder / "bench.csv").read_text().startswith("t,pwm_us,omega_rad_s,thrust_n,torque_nm\n")
    truth = json.loads((folder / "bench.json").read_text())
    assert truth["kind"] == "synthetic_testbench" and truth["thrust_coeff"] == 1.804e-5
    assert truth["config"]["seed"] == 1 and truth["vehicle"] == "thesis-quad"
    assert "500 samples, 10 PWM steps 1100…2000 µs" in made_out


def test_testbench_writes_the_actuator_block_calibration_report_and_three_plots(fitted):
    (_, code), _, _, folder = fitted
    assert code == 0
    for name in ("actuator.yaml", "motor_calibration.yaml", "report.json", "thrust_vs_omega2.png",
                 "torque_vs_omega2.png", "pwm_vs_omega.png"):
        assert (folder / "fit" / name).stat().st_size > 0, name
    actuator = yaml.safe_load((folder / "fit" / "actuator.yaml").read_text())["actuator"]
    assert actuator["kind"] == "rad_s"
    assert set(actuator) == {"kind", "thrust_coeff", "torque_coeff", "min", "max"}
    calibration = yaml.safe_load((folder / "fit" / "motor_calibration.yaml").read_text())
    assert calibration["source"] == f"quad sysid testbench {folder / 'bench.csv'}"


def test_the_report_holds_estimates_errors_r_squared_samples_and_the_truth_comparison(fitted):
    _, _, _, folder = fitted
    report = json.loads((folder / "fit" / "report.json").read_text())
    for key in ("thrust_coeff", "torque_coeff"):
        assert {"estimate", "standard_error", "r_squared", "n", "affine_check"} <= set(report[key])
    assert report["samples"]["used"] + report["samples"]["discarded"] == report["samples"]["total"] == 500
    assert len(report["steps"]) == 10 and report["settling"]["method"] == "auto"
    assert abs(report["truth"]["thrust_coeff_error"]) < 0.01
    assert abs(report["truth"]["torque_coeff_error"]) < 3 * report["torque_coeff"]["relative_standard_error"]


def test_testbench_prints_the_step_table_the_coefficients_and_the_truth_errors(fitted):
    _, _, stdout, folder = fitted
    report = json.loads((folder / "fit" / "report.json").read_text())
    assert re.search(r"^\s+1100\s+\d+/50\s", stdout, re.MULTILINE)
    ct = re.search(r"^ct \[N/\(rad/s\)²\]\s+(\S+)", stdout, re.MULTILINE)
    assert ct and float(ct.group(1)) == pytest.approx(report["thrust_coeff"]["estimate"], rel=1e-5)
    assert re.search(r"^cτ \[N m/\(rad/s\)²\]", stdout, re.MULTILINE)
    assert "against the truth in the sidecar: ct" in stdout
    assert "written: " in stdout


def test_inertia_prints_the_share_table_and_the_izz_explanation_and_writes_json(tmp_path, capsys):
    out = tmp_path / "inertia.json"
    code = main(["sysid", "inertia", str(bundled_components("thesis")), "--json", str(out)])
    stdout = capsys.readouterr().out
    assert code == 0
    assert re.search(r"^total\s+2\.5450\s+0\.054098\s+0\.054098\s+0\.105621", stdout, re.MULTILINE)
    assert re.search(r"^corner assembly\s+point\s+4\s+0\.4800\s+0\.034992\s+64\.7%", stdout, re.MULTILINE)
    assert "Izz +0.001584 (+1.52%)" in stdout
    assert "perpendicular-axis theorem" in stdout
    data = json.loads(out.read_text())
    assert data["inertia_kgm2"] == pytest.approx([0.054098, 0.054098, 0.105621], abs=5e-7)
    assert data["reference"]["out_of_plane_kgm2"] == pytest.approx(0.004159, abs=1e-6)


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_help_of_each_sysid_subcommand_exits_0_and_explains_every_option(name, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["sysid", name, "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    parser = argparse.ArgumentParser()
    SUBCOMMANDS[name].add_arguments(parser)
    for action in parser._actions:
        if action.dest == "help":
            continue
        assert action.help, f"{name} {action.option_strings or action.dest} has no help"
        for option in action.option_strings or [action.metavar or action.dest]:
            assert option in text, option
    assert "example:" in text


def test_a_testbench_file_missing_a_column_exits_2_with_one_line_naming_file_and_column(tmp_path, capsys):
    bench = tmp_path / "bench.csv"
    bench.write_text("t,pwm_us,omega_rad_s,thrust_n\n0,1100,100,0.2\n")
    code = main(["sysid", "testbench", str(bench), "--out", str(tmp_path / "fit")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"quad sysid: error: {bench}: missing column(s) torque_nm")
    assert not (tmp_path / "fit").exists()


def test_make_testbench_refuses_a_vehicle_without_a_rad_s_actuator_naming_it(tmp_path, capsys):
    vehicle = str(bundled_vehicle("crazyflie21"))
    code = main(["sysid", "make-testbench", "--vehicle", vehicle, "--out", str(tmp_path / "b.csv")])
    err = capsys.readouterr().err
    assert code == 2
    assert vehicle in err and "actuator.kind" in err and "rad_s" in err
    assert not (tmp_path / "b.csv").exists()


def test_a_bad_components_file_exits_2_naming_the_file_and_the_key(tmp_path, capsys):
    parts = tmp_path / "parts.yaml"
    parts.write_text("components:\n  - {kind: point, mass_kg: 0}\n")
    code = main(["sysid", "inertia", str(parts)])
    err = capsys.readouterr().err
    assert code == 2
    assert f"{parts}: components[0].mass_kg = 0.0: must be positive" in err


def test_make_testbench_refuses_a_json_out_its_truth_would_overwrite(tmp_path, capsys):
    code = main(["sysid", "make-testbench", "--vehicle", THESIS, "--out", str(tmp_path / "bench.json")])
    assert code == 2 and "name the CSV .csv" in capsys.readouterr().err
    assert not (tmp_path / "bench.json").exists()
