"""`quad motors` refuses a non-finite or out-of-range number before a motor is armed, and no
value can make its hold loop endless (tools.motors_cmd)."""

from __future__ import annotations

import contextlib
import io
import math
import subprocess
import sys
from pathlib import Path

import pytest

import drivers.registry
from drivers.interface import ArmState
from tools import motors_cmd
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
TEST = ("test", "--driver", "dry-run://", "--motor", "1", "--speed", "200", "--yes")
DISARM_US = 1000.0                                   # dry-run:// is PWM by default


def quad_motors_subprocess(*argv: str) -> subprocess.CompletedProcess:
    """`quad motors ...` in its own interpreter, killed after 30 s: a hang fails, not blocks."""
    return subprocess.run([sys.executable, "-m", "tools.cli", "motors", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=30, check=False)


@pytest.mark.parametrize(("option", "value"), [
    ("--seconds", "nan"),             # held the motor at speed forever
    ("--seconds", "inf"),
    ("--seconds", "1e9"),
    ("--rate", "1e9"),                # a ramp of 1e9 writes
    ("--rate", "0.001"),              # each ramp step held 1000 s
    ("--ramp", "1e9"),
])
def test_a_value_that_would_spin_a_motor_for_ever_exits_2_naming_it(option, value):
    result = quad_motors_subprocess(*TEST, option, value)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("quad motors: error:") and f"{option} {float(value):g}" in lines[0]
    assert "ramping" not in result.stdout                # refused before anything spun


def test_an_endless_calibration_wait_exits_2_naming_it():
    result = quad_motors_subprocess("calibrate", "--driver", "dry-run://", "--yes",
                                    "--step-seconds", "inf")
    assert result.returncode == 2, result.stderr
    assert "quad motors: error: --step-seconds inf" in result.stderr
    assert "sending" not in result.stdout                # no full throttle was sent


@pytest.fixture
def quad_motors(monkeypatch):
    """`quad motors ...` in this process: (exit code, stderr, the MotorOutput it opened or None)."""
    opened = []
    real = drivers.registry.open_driver

    def spy(uri, **kwargs):
        opened.append(real(uri, **kwargs))
        return opened[-1]

    monkeypatch.setattr("tools.motors_cmd.open_driver", spy)

    def run(*argv):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["motors", *argv])
        return code, err.getvalue(), opened[-1] if opened else None

    return run


@pytest.mark.parametrize(("argv", "named"), [
    ((*TEST, "--rate", "inf"), "--rate inf"),                        # ZeroDivisionError
    ((*TEST, "--rate", "nan"), "--rate nan"),
    ((*TEST, "--ramp", "nan"), "--ramp nan"),                        # failed once armed
    ((*TEST, "--seconds", "-1"), "--seconds -1"),
    (("calibrate", "--driver", "dry-run://", "--yes", "--step-seconds", "-1"), "--step-seconds -1"),
    (("calibrate", "--driver", "dry-run://", "--yes", "--step-seconds", "nan"), "--step-seconds nan"),
])
def test_a_bad_number_exits_2_naming_it_before_any_motor_is_driven(quad_motors, argv, named):
    code, err, motors = quad_motors(*argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"quad motors: error: {named}"), err
    if motors is not None:
        assert all(r.commands == (DISARM_US,) * 4 for r in motors.backend.records)


def test_a_valid_short_test_runs_to_completion_and_ends_disarmed(quad_motors):
    code, err, motors = quad_motors(*TEST, "--seconds", "0.05", "--ramp", "0.02", "--rate", "1000")
    assert code == 0, err
    commands = [r.commands for r in motors.backend.records]
    assert max(c[0] for c in commands) > DISARM_US                     # motor 1 spun
    assert all(c[1:] == (DISARM_US,) * 3 for c in commands)            # the others did not
    assert commands[-1] == (DISARM_US,) * 4
    assert motors.state is ArmState.CLOSED


class _CountingMotors:
    """Stands in for a MotorOutput; a runaway hold fails after 200 writes instead of hanging."""

    def __init__(self):
        self.writes = 0

    def write(self, speeds):
        self.writes += 1
        assert self.writes < 200, "hold did not end"


@pytest.mark.parametrize("seconds", [math.nan, math.inf, -1.0, 1e9])
def test_the_hold_loop_refuses_a_duration_it_could_not_end(seconds):
    motors = _CountingMotors()
    ticker = motors_cmd._Ticker(motors, 1000.0)
    with pytest.raises(ValueError, match="cannot hold"):
        ticker.hold([math.nan] * 4, seconds)
    assert motors.writes == 0

