"""The shared driver behaviour: clamping, NaN, arming, motor order, safe exit (drivers.output)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from drivers import ArmState, DriverClosedError, MotorDriver, MotorOutput, open_driver
from drivers.calibration import Calibration, default_calibration
from drivers.dryrun import DryRunBackend
from drivers.fakes.sysfs_pwm import FakeSysfsPwm
from drivers.interface import Unit

ROOT = Path(__file__).resolve().parents[2]
PWM = default_calibration(Unit.PWM_US)            # 1100 us = 100 rad/s ... 2000 us = 750 rad/s


def dry(slots=(0, 1, 2, 3), calibration=PWM) -> MotorOutput:
    return MotorOutput(DryRunBackend(Unit.PWM_US), calibration, slots, uri="dry-run://")


def last(motors: MotorOutput) -> tuple[float, ...]:
    return motors.backend.records[-1].commands


def test_motor_output_satisfies_the_runtime_protocol():
    assert isinstance(dry(), MotorDriver)


def test_construction_sends_the_disarm_value_at_once():
    motors = dry()
    assert motors.state is ArmState.DISARMED
    assert [r.commands for r in motors.backend.records] == [(1000.0,) * 4]


def test_an_armed_write_maps_speeds_through_the_calibration():
    motors = dry()
    motors.arm()
    motors.write([100.0, 425.0, 750.0, 262.5])
    assert last(motors) == pytest.approx((1100.0, 1550.0, 2000.0, 1325.0), abs=1e-3)


def test_speeds_outside_the_calibrated_range_are_clamped():
    motors = dry()
    motors.arm()
    motors.write([0.0, 99.0, 751.0, 1e9])
    assert last(motors) == (1100.0, 1100.0, 2000.0, 2000.0)


def test_nan_or_inf_sends_that_motor_its_disarm_value():
    motors = dry()
    motors.arm()
    motors.write([math.nan, 425.0, math.inf, -math.inf])
    assert last(motors) == pytest.approx((1000.0, 1550.0, 1000.0, 1000.0))


def test_a_write_while_disarmed_sends_the_disarm_value():
    motors = dry()
    motors.write([500.0] * 4)
    assert last(motors) == (1000.0,) * 4
    motors.arm()
    motors.write([500.0] * 4)
    motors.disarm()
    assert last(motors) == (1000.0,) * 4
    motors.write([500.0] * 4)
    assert last(motors) == (1000.0,) * 4 and motors.state is ArmState.DISARMED


def test_a_write_of_the_wrong_length_is_refused():
    motors = dry()
    motors.arm()
    with pytest.raises(ValueError, match="4 rotor speeds"):
        motors.write([400.0] * 3)


def test_numpy_arrays_are_accepted_as_speeds():
    np = pytest.importorskip("numpy")
    motors = dry()
    motors.arm()
    motors.write(np.array([100.0, np.nan, 750.0, 425.0]))
    assert last(motors) == pytest.approx((1100.0, 1000.0, 2000.0, 1550.0))


def test_motor_i_goes_to_slot_of_motor_i_and_commands_read_back_in_motor_order():
    motors = dry(slots=(2, 0, 3, 1))
    motors.arm()
    motors.write([100.0, 425.0, 750.0, 262.5])        # motors 1..4
    assert last(motors) == pytest.approx((1550.0, 1325.0, 1100.0, 2000.0), abs=1e-3)
    assert motors.commands == pytest.approx((1100.0, 1550.0, 2000.0, 1325.0), abs=1e-3)


def test_a_slot_map_that_is_not_a_permutation_is_refused():
    with pytest.raises(ValueError, match="permutation"):
        dry(slots=(0, 1, 1, 3))


def test_a_calibration_in_another_unit_is_refused():
    with pytest.raises(ValueError, match="dshot_throttle.*takes pwm_us"):
        dry(calibration=default_calibration(Unit.DSHOT_THROTTLE))


def test_close_leaves_the_disarm_value_and_later_writes_fail():
    motors = dry()
    motors.arm()
    motors.write([500.0] * 4)
    motors.close()
    assert motors.state is ArmState.CLOSED and motors.backend.closed
    assert last(motors) == (1000.0,) * 4
    with pytest.raises(DriverClosedError):
        motors.write([500.0] * 4)
    with pytest.raises(DriverClosedError):
        motors.arm()
    motors.close()                                     # idempotent


def test_the_context_manager_disarms_on_exit_and_on_an_exception():
    with dry() as motors:
        motors.arm()
        motors.write([600.0] * 4)
    assert last(motors) == (1000.0,) * 4 and motors.state is ArmState.CLOSED
    with pytest.raises(ZeroDivisionError), dry() as motors:
        motors.arm()
        motors.write([600.0] * 4)
        _ = 1 / 0
    assert last(motors) == (1000.0,) * 4 and motors.state is ArmState.CLOSED


def test_sigterm_inside_the_context_disarms_and_exits_with_143():
    with pytest.raises(SystemExit) as caught, dry() as motors:
        motors.arm()
        motors.write([600.0] * 4)
        os.kill(os.getpid(), signal.SIGTERM)
        motors.write([600.0] * 4)                      # not reached: the handler exits
    assert caught.value.code == 143
    assert last(motors) == (1000.0,) * 4
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


class SignalledMidOutput(DryRunBackend):
    """A back-end that receives SIGTERM half-way through one output, then finishes it: as a
    pipelined pigpio back-end does when the signal lands between its send and its replies."""

    def __init__(self):
        super().__init__(Unit.PWM_US)
        self.signal_on_next, self.finished = False, []

    def output(self, commands):
        if self.signal_on_next:
            self.signal_on_next = False
            os.kill(os.getpid(), signal.SIGTERM)        # the handler runs here, inside the output
            self.finished.append(tuple(commands))       # … and the output still completes
        super().output(commands)


def test_a_sigterm_inside_an_output_lets_it_finish_then_disarms_and_exits_with_143():
    backend = SignalledMidOutput()
    motors = MotorOutput(backend, PWM, (0, 1, 2, 3), uri="dry-run://")
    with pytest.raises(SystemExit) as caught, motors:
        motors.arm()
        backend.signal_on_next = True
        motors.write([600.0] * 4)
        motors.write([600.0] * 4)                      # not reached: the exit follows the output
    assert caught.value.code == 143
    assert len(backend.finished) == 1 and backend.records[-2].commands == backend.finished[0]
    assert last(motors) == (1000.0,) * 4                # then close sent the disarm value


def test_sigterm_with_a_previous_handler_disarms_refuses_to_rearm_and_chains():
    seen = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        with dry() as motors:
            motors.arm()
            os.kill(os.getpid(), signal.SIGTERM)
            assert seen == [signal.SIGTERM]
            assert motors.state is ArmState.DISARMED and last(motors) == (1000.0,) * 4
            motors.write([600.0] * 4)
            assert last(motors) == (1000.0,) * 4
            with pytest.raises(RuntimeError, match="SIGTERM"):
                motors.arm()
        assert signal.getsignal(signal.SIGTERM) is not motors._on_sigterm
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_raw_commands_need_the_driver_armed_and_stay_in_the_units_range():
    motors = dry()
    with pytest.raises(RuntimeError, match="armed"):
        motors.write_commands([2000.0] * 4)
    motors.arm()
    motors.write_commands([2000.0, 1000.0, 1500.0, 1000.0])
    assert last(motors) == (2000.0, 1000.0, 1500.0, 1000.0)
    with pytest.raises(ValueError, match="motor 2"):
        motors.write_commands([1500.0, 2100.0, 1500.0, 1500.0])


def test_special_commands_are_refused_while_armed_and_by_drivers_without_them():
    motors = dry()
    with pytest.raises(ValueError, match="no special commands"):
        motors.special_command(7)
    motors.arm()
    with pytest.raises(RuntimeError, match="only while disarmed"):
        motors.special_command(7)


def test_rotor_speeds_is_none_without_telemetry():
    assert dry().rotor_speeds() is None


def test_a_sigterm_to_a_flying_process_leaves_the_pwm_outputs_at_the_disarm_pulse(tmp_path):
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from drivers import open_driver
        with open_driver("pwm+sysfs://pwmchip0/0,1,2,3?rate=400", root={str(tmp_path)!r}) as motors:
            motors.arm()
            motors.write([700.0, 700.0, 700.0, 700.0])
            print("flying", flush=True)
            while True:
                motors.write([700.0, 700.0, 700.0, 700.0])
                time.sleep(0.005)
    """)
    with FakeSysfsPwm(tmp_path) as tree:
        child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        try:
            assert child.stdout.readline().strip() == "flying", child.stderr.read()
            assert tree.pulse_us("pwmchip0", 0) == pytest.approx(1930.77, abs=0.01)  # 700 rad/s
            child.send_signal(signal.SIGTERM)
            assert child.wait(timeout=20) == 143
        finally:
            child.kill()
        assert [tree.pulse_us("pwmchip0", c) for c in range(4)] == [1000.0] * 4


def test_open_driver_returns_a_motor_output_in_the_disarmed_state():
    motors = open_driver("dry-run://?unit=rad_s")
    assert isinstance(motors, MotorOutput) and motors.state is ArmState.DISARMED
    assert motors.calibration == Calibration.identity(100, 750)


class LockedBackend(DryRunBackend):
    """Holds a non-reentrant lock while outputting, as the pigpio client does; sends itself
    SIGTERM in the middle of the output named by `kill_at`."""

    def __init__(self, kill_at: int):
        super().__init__(Unit.PWM_US)
        self.lock, self.kill_at, self.reentered = threading.Lock(), kill_at, False

    def output(self, commands):
        if not self.lock.acquire(timeout=1):
            self.reentered = True
            raise RuntimeError("output re-entered from the signal handler")
        try:
            super().output(commands)
            if len(self.records) == self.kill_at:
                os.kill(os.getpid(), signal.SIGTERM)
        finally:
            self.lock.release()


def test_a_sigterm_in_the_middle_of_an_output_does_not_reenter_the_back_end():
    backend = LockedBackend(kill_at=3)                 # construction, then two armed writes
    with pytest.raises(SystemExit) as caught, MotorOutput(backend, PWM) as motors:
        motors.arm()
        motors.write([600.0] * 4)
        motors.write([650.0] * 4)                      # SIGTERM arrives inside this output
    assert caught.value.code == 143 and not backend.reentered
    assert motors.state is ArmState.CLOSED and backend.records[-1].commands == (1000.0,) * 4
