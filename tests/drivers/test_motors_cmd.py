"""Smoke runs of `quad motors test|order|calibrate` on dry-run and fake back-ends, and the
numbers it refuses before a motor is armed — no value can make its hold loop endless
(tools.motors_cmd)."""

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
from tools.cli import COMMANDS, main


@pytest.fixture
def recorded(monkeypatch):
    """Run `quad ...` and keep the MotorOutput it opened: (exit code, stdout, motors)."""
    opened = []
    real = drivers.registry.open_driver

    def spy(uri, **kwargs):
        opened.append(real(uri, **kwargs))
        return opened[-1]

    monkeypatch.setattr("tools.motors_cmd.open_driver", spy)

    def run(*argv):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = main(["motors", *argv])
        return code, out.getvalue(), opened[-1] if opened else None

    return run


FAST = ("--seconds", "0.05", "--ramp", "0.04", "--rate", "200", "--yes")


def test_the_motors_command_is_in_the_cli_table():
    assert "motors" in COMMANDS


def test_motor_test_spins_only_the_chosen_motor_up_to_the_speed_and_back(recorded):
    code, stdout, motors = recorded("test", "--driver", "dry-run://?unit=rad_s", "--motor", "3",
                                    "--speed", "300", *FAST)
    assert code == 0
    commands = [r.commands for r in motors.backend.records]
    assert max(c[2] for c in commands) == pytest.approx(300.0)
    assert all(c[0] == c[1] == c[3] == 0.0 for c in commands)             # others stay off
    assert commands[-1] == (0.0,) * 4
    peak = [c[2] for c in commands].index(300.0)
    assert all(a <= b for a, b in zip([c[2] for c in commands[1:peak]], [c[2] for c in commands[2:peak]]))
    assert "motor 3 (front-left, should turn clockwise" in stdout and "disarmed" in stdout


def test_motor_order_spins_motors_one_to_four_in_turn(recorded):
    code, stdout, motors = recorded("order", "--driver", "dry-run://?unit=rad_s", "--speed", "200",
                                    *FAST)
    assert code == 0
    spinning = [next(i for i, w in enumerate(r.commands) if w > 0)
                for r in motors.backend.records if any(w > 0 for w in r.commands)]
    assert [m for i, m in enumerate(spinning) if i == 0 or spinning[i - 1] != m] == [0, 1, 2, 3]
    for name in ("front-right", "rear-left", "front-left", "rear-right"):
        assert name in stdout


def test_motor_test_refuses_without_confirmation_when_there_is_no_terminal(recorded, monkeypatch):
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    code, _, motors = recorded("test", "--driver", "dry-run://", "--motor", "1", "--speed", "300")
    assert code == 2
    assert all(r.commands == (1000.0,) * 4 for r in motors.backend.records)


def test_a_speed_outside_the_calibration_is_refused(recorded):
    code, _, _ = recorded("test", "--driver", "dry-run://", "--motor", "1", "--speed", "900", *FAST)
    assert code == 2


def test_calibrate_sends_full_then_minimum_throttle_then_disarms(recorded):
    code, stdout, motors = recorded("calibrate", "--driver", "dry-run://", "--yes",
                                    "--step-seconds", "0.01")
    assert code == 0
    sequence = [r.commands for r in motors.backend.records]
    steps = [c for i, c in enumerate(sequence) if i == 0 or sequence[i - 1] != c]
    assert steps == [(1000.0,) * 4, (2000.0,) * 4, (1000.0,) * 4]
    assert motors.state.value == "closed"
    assert "UNPLUGGED" in stdout


def test_calibrate_is_refused_for_dshot_and_the_simulator(recorded):
    code, _, _ = recorded("calibrate", "--driver", "dry-run://?unit=dshot_throttle", "--yes",
                          "--step-seconds", "0")
    assert code == 2


def test_motors_help_mentions_propellers_off():
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        main(["motors", "--help"])
    assert "REMOVE THE PROPELLERS" in out.getvalue()


# --- numbers refused before a motor is armed ------------------------------------------------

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


@pytest.mark.parametrize(("argv", "named"), [
    ((*TEST, "--rate", "inf"), "--rate inf"),                        # ZeroDivisionError
    ((*TEST, "--rate", "nan"), "--rate nan"),
    ((*TEST, "--ramp", "nan"), "--ramp nan"),                        # failed once armed
    ((*TEST, "--seconds", "-1"), "--seconds -1"),
    (("calibrate", "--driver", "dry-run://", "--yes", "--step-seconds", "-1"), "--step-seconds -1"),
    (("calibrate", "--driver", "dry-run://", "--yes", "--step-seconds", "nan"), "--step-seconds nan"),
])
def test_a_bad_number_exits_2_naming_it_before_any_motor_is_driven(recorded, capsys, argv, named):
    code, _, motors = recorded(*argv)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"quad motors: error: {named}"), err
    if motors is not None:
        assert all(r.commands == (DISARM_US,) * 4 for r in motors.backend.records)


def test_a_valid_short_test_runs_to_completion_and_ends_disarmed(recorded):
    code, out, motors = recorded(*TEST, "--seconds", "0.05", "--ramp", "0.02", "--rate", "1000")
    assert code == 0, out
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

