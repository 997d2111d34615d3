"""Choosing a driver by URI from the one explicit table (drivers.registry)."""

from __future__ import annotations

import pytest

from drivers import DRIVERS, open_driver
from drivers.calibration import load_calibration
from drivers.dryrun import DryRunBackend
from drivers.fakes.pca9685_bus import FakePca9685Bus
from drivers.interface import Unit
from sim.errors import ConfigError


def test_the_table_holds_exactly_the_six_documented_schemes():
    assert list(DRIVERS) == ["pwm+pigpio", "pwm+sysfs", "pwm+pca9685", "dshot+serial", "sim",
                             "dry-run"]


@pytest.mark.parametrize("uri", ["pwm://17,18,27,22", "dshot:///dev/ttyACM0", "dry-run", "17,18"])
def test_an_unknown_scheme_is_refused_listing_the_known_ones(uri):
    with pytest.raises(ValueError, match="unknown driver.*pwm\\+pigpio://.*dry-run://"):
        open_driver(uri)


def test_an_unknown_query_option_is_refused_naming_it():
    with pytest.raises(ValueError, match="unknown option 'speed'"):
        open_driver("dry-run://?speed=3")


def test_an_unexpected_keyword_is_refused_naming_it():
    with pytest.raises(TypeError, match="unexpected keyword arguments bogus"):
        open_driver("dry-run://", bogus=1)


def test_dry_run_takes_its_unit_from_the_query():
    motors = open_driver("dry-run://?unit=dshot_throttle")
    assert isinstance(motors.backend, DryRunBackend)
    assert motors.unit is Unit.DSHOT_THROTTLE and motors.disarm_value == 0.0
    motors.arm()
    motors.write([388.8889, 100.0, 750.0, 0.0])
    assert motors.backend.records[-1].commands == pytest.approx((1046.0, 246.0, 2047.0, 246.0),
                                                                abs=1e-3)


def test_a_calibration_file_is_taken_from_the_query_or_a_keyword(tmp_path):
    path = tmp_path / "motor_calibration.yaml"
    path.write_text("unit: pwm_us\ncommand: [1200, 1800]\nomega_rad_s: [200, 700]\n")
    by_query = open_driver(f"pwm+pca9685://i2c-1/0x40/0,1,2,3?calibration={path}",
                           bus=FakePca9685Bus())
    by_keyword = open_driver("dry-run://", calibration=load_calibration(path))
    assert by_query.calibration.path == by_keyword.calibration.path == str(path)
    by_keyword.arm()
    by_keyword.write([100.0, 450.0, 700.0, 900.0])
    assert by_keyword.backend.records[-1].commands == (1200.0, 1500.0, 1800.0, 1800.0)


def test_a_bad_calibration_fails_before_any_hardware_is_touched(tmp_path):
    path = tmp_path / "motor_calibration.yaml"
    path.write_text("unit: pwm_us\ncommand: [1200, 1800]\nomega_rad_s: [700, 200]\n")
    bus = FakePca9685Bus()
    with pytest.raises(ConfigError, match=r"omega_rad_s\[1\]"):
        open_driver(f"pwm+pca9685://i2c-1/0x40/0,1,2,3?calibration={path}", bus=bus)
    assert bus.log == []


def test_dshot_ports_must_use_each_bridge_port_once():
    with pytest.raises(ValueError, match="each bridge port 0-3 once"):
        open_driver("dshot+serial:///dev/null?ports=0,0,1,2")
