"""motor_calibration.yaml: loading, validation errors, interpolation both ways (drivers.calibration)."""

from __future__ import annotations

import math

import pytest
import yaml

from drivers.calibration import (
    DEFAULTS,
    Calibration,
    default_calibration,
    load_calibration,
    parse_calibration,
)
from drivers.interface import Unit
from sim.errors import ConfigError, YamlLoader

GOOD = """\
unit: pwm_us
command: [1100, 1500, 2000]
omega_rad_s: [105.0, 400.0, 748.9]
source: "quad sysid testbench bench.csv"
"""


@pytest.fixture
def write(tmp_path):
    def make(text: str):
        path = tmp_path / "motor_calibration.yaml"
        path.write_text(text)
        return path
    return make


def test_a_good_file_loads_with_its_unit_points_and_source(write):
    cal = load_calibration(write(GOOD))
    assert cal.unit is Unit.PWM_US
    assert cal.command == (1100.0, 1500.0, 2000.0)
    assert cal.omega_rad_s == (105.0, 400.0, 748.9)
    assert cal.source == "quad sysid testbench bench.csv"


def test_interpolation_is_piecewise_linear_both_ways(write):
    cal = load_calibration(write(GOOD))
    assert cal.command_for(400.0) == 1500.0
    assert cal.command_for(252.5) == pytest.approx(1300.0)          # halfway on segment 1
    assert cal.omega_for(1750.0) == pytest.approx((400.0 + 748.9) / 2)
    for omega in (105.0, 200.0, 399.9, 600.0, 748.9):
        assert cal.omega_for(cal.command_for(omega)) == pytest.approx(omega)


def test_speeds_and_commands_outside_the_table_clamp_to_its_ends(write):
    cal = load_calibration(write(GOOD))
    assert cal.command_for(0.0) == 1100.0 and cal.command_for(1e6) == 2000.0
    assert cal.omega_for(900.0) == 105.0 and cal.omega_for(2500.0) == 748.9


def test_a_missing_file_is_an_error_naming_the_file(tmp_path):
    with pytest.raises(ConfigError, match="nope.yaml.*cannot be read"):
        load_calibration(tmp_path / "nope.yaml")


@pytest.mark.parametrize("text, key, value", [
    (GOOD.replace("[105.0, 400.0, 748.9]", "[105.0, 90.0, 748.9]"), "omega_rad_s[1]", "90.0"),
    (GOOD.replace("[1100, 1500, 2000]", "[1100, 1100, 2000]"), "command[1]", "1100"),
    (GOOD.replace("[1100, 1500, 2000]", "[1100, 1500, 2100]"), "command[2]", "2100"),
    (GOOD.replace("[105.0, 400.0, 748.9]", "[105.0, .nan, 748.9]"), "omega_rad_s[1]", "nan"),
    (GOOD.replace("[105.0, 400.0, 748.9]", "[105.0, 748.9]"), "omega_rad_s", "2 values"),
    (GOOD.replace("[1100, 1500, 2000]", "[1100]"), "command", "[1100]"),
    (GOOD.replace("pwm_us", "percent"), "unit", "percent"),
    (GOOD + "gain: 2\n", "gain", None),
    (GOOD.replace("command: [1100, 1500, 2000]\n", ""), "command", None),
])
def test_a_bad_file_fails_naming_the_key_the_value_and_the_file(write, text, key, value):
    path = write(text)
    with pytest.raises(ConfigError) as caught:
        load_calibration(path)
    assert caught.value.source == str(path)
    assert caught.value.key == key
    if value is not None:
        assert value in str(caught.value)
    assert str(path) in str(caught.value)


def test_dshot_calibrations_must_stay_within_48_to_2047(write):
    with pytest.raises(ConfigError, match=r"command\[0\].*48..2047"):
        load_calibration(write("unit: dshot_throttle\ncommand: [40, 2047]\nomega_rad_s: [100, 750]\n"))


def test_yaml_12_exponent_floats_are_numbers():
    cal = parse_calibration({"unit": "pwm_us", "command": [1.1e3, 2e3],
                             "omega_rad_s": [1e2, 7.5e2]})
    assert cal.command_for(425.0) == pytest.approx(1550.0)


def test_the_bundled_defaults_are_valid_and_span_100_to_750_rad_s():
    for unit, path in DEFAULTS.items():
        cal = default_calibration(unit)
        assert cal.path == str(path) and cal.unit is unit
        assert (cal.omega_min, cal.omega_max) == (100.0, 750.0)
    pwm = default_calibration(Unit.PWM_US)
    assert (pwm.command[0], pwm.command[-1]) == (1100.0, 2000.0)
    assert pwm.command_for(425.0) == pytest.approx(1550.0, abs=1e-3)     # the assumed line
    dshot = default_calibration(Unit.DSHOT_THROTTLE)
    assert (dshot.command[0], dshot.command[-1]) == (246.0, 2047.0)


def test_the_identity_map_clamps_rotor_speeds_to_its_range():
    cal = Calibration.identity(100, 750)
    assert cal.command_for(50) == 100 and cal.command_for(300) == 300 and cal.command_for(800) == 750
    with pytest.raises(ValueError):
        Calibration.identity(750, 100)
    assert math.isfinite(cal.command_for(749.999))


def test_the_file_quad_sysid_writes_loads_and_maps_like_the_fit():
    testbench = pytest.importorskip("sysid.testbench")
    pmap = testbench.PwmMap(command=(1100.0, 1300.0, 1600.0, 2000.0),
                            omega_rad_s=(105.04, 260.3, 480.25, 748.9), levels=())
    text = testbench.motor_calibration_yaml(pmap, 'quad sysid testbench "bench.csv"')
    cal = parse_calibration(yaml.load(text, Loader=YamlLoader), "<sysid output>")
    assert cal.command == pmap.command                     # the writer rounds speeds to 0.1
    assert cal.omega_rad_s == pytest.approx(pmap.omega_rad_s, abs=0.051)
    for omega in (105.04, 200.0, 480.25, 700.0):
        assert cal.command_for(omega) == pytest.approx(float(pmap.pwm(omega)), abs=0.2)
