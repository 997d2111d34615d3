"""Smoke runs of `quad motors test|order|calibrate` on dry-run and fake back-ends (tools.motors_cmd)."""

from __future__ import annotations

import contextlib
import io

import pytest

import drivers.registry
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
