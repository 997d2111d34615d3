"""`MotorOutput`: the behaviour every motor driver shares, written once.

- rotor speeds are clamped to the calibrated range and turned into commands through the
  calibration (`drivers.calibration`);
- NaN or inf for a motor sends that motor's disarm value (PX4's `ActuatorMotors` rule), and
  so does every write while disarmed;
- SPEC §2 motor i (1 front-right, 2 rear-left, 3 front-left, 4 rear-right) goes to output
  slot `slot_of_motor[i-1]` of the back-end, and telemetry comes back the same way;
- as a context manager it leaves every motor at the disarm value on exit, on an exception
  and on SIGTERM (the handler disarms, refuses to re-arm, then hands over to the previous
  handler, or exits with status 143). A SIGTERM that lands while a back-end is in the
  middle of an output (holding its client's lock, say) does no I/O of its own: the state
  turns DISARMED at once and the disarm value goes out as the stack unwinds into `close`,
  or with the next write;
- the state is an `ArmState`.
"""

from __future__ import annotations

import logging
import math
import signal
import threading
from collections.abc import Sequence

from drivers.calibration import Calibration
from drivers.interface import UNIT_RANGE, ArmState, Backend, Unit

log = logging.getLogger(__name__)

MOTORS = 4
MOTOR_NAMES = ("front-right", "rear-left", "front-left", "rear-right")          # SPEC §2
MOTOR_SPIN = ("counter-clockwise", "counter-clockwise", "clockwise", "clockwise")


class DriverClosedError(RuntimeError):
    """The driver was closed; its hardware is released."""


class MotorOutput:
    """A `MotorDriver`: a back-end plus calibration, clamping, arming and a safe exit."""

    def __init__(self, backend: Backend, calibration: Calibration,
                 slot_of_motor: Sequence[int] = (0, 1, 2, 3), uri: str = ""):
        if calibration.unit is not backend.unit:
            backend.close()
            raise ValueError(f"{calibration.path}: calibration is in {calibration.unit.value} but "
                             f"the driver {uri or backend.description} takes {backend.unit.value}")
        slots = tuple(int(s) for s in slot_of_motor)
        if sorted(slots) != list(range(MOTORS)):
            backend.close()
            raise ValueError(f"slot_of_motor must be a permutation of 0..3, got {slot_of_motor!r}")
        self.uri = uri
        self.backend = backend
        self.calibration = calibration
        self.slot_of_motor = slots
        self._disarm = float(backend.disarm_value)
        self._disarm_out = [self._disarm] * MOTORS
        self._out = [self._disarm] * MOTORS
        self._state = ArmState.DISARMED
        self._terminated = False
        self._previous_sigterm = None
        self._sigterm_installed = False
        self._busy = False                      # inside backend.output (see _on_sigterm)
        self._exit_pending: int | None = None   # a SIGTERM's exit status, held until the output is whole
        self._send(self._disarm_out)

    # --- state -------------------------------------------------------------------------

    @property
    def state(self) -> ArmState:
        return self._state

    @property
    def unit(self) -> Unit:
        return self.backend.unit

    @property
    def disarm_value(self) -> float:
        return self._disarm

    @property
    def commands(self) -> tuple[float, ...]:
        """The last command sent to each motor, motors 1-4, in the back-end's unit."""
        out = self._out if self._state is ArmState.ARMED else self._disarm_out
        return tuple(out[s] for s in self.slot_of_motor)

    def arm(self) -> None:
        if self._state is ArmState.CLOSED:
            raise DriverClosedError(f"{self.uri}: cannot arm a closed driver")
        if self._terminated:
            raise RuntimeError(f"{self.uri}: SIGTERM was received; the driver stays disarmed")
        self._state = ArmState.ARMED

    def disarm(self) -> None:
        if self._state is ArmState.CLOSED:
            return
        self._state = ArmState.DISARMED
        self._out[:] = self._disarm_out
        self._send(self._disarm_out)

    def close(self) -> None:
        if self._state is ArmState.CLOSED:
            return
        try:
            self.disarm()
        finally:
            self._state = ArmState.CLOSED
            self._restore_sigterm()
            self.backend.close()

    # --- the tick ----------------------------------------------------------------------

    def _send(self, commands) -> None:
        self._busy = True
        try:
            self.backend.output(commands)
        finally:
            self._busy = False
            if self._exit_pending is not None:     # a SIGTERM arrived inside the output
                status, self._exit_pending = self._exit_pending, None
                raise SystemExit(status)

    def write(self, omega_rad_s: Sequence[float]) -> None:
        """Four rotor speeds [rad/s], motors 1-4; see the module docstring for the rules."""
        state = self._state
        if state is not ArmState.ARMED:
            if state is ArmState.CLOSED:
                raise DriverClosedError(f"{self.uri}: write after close")
            self._send(self._disarm_out)
            return
        if len(omega_rad_s) != MOTORS:
            raise ValueError(f"write() takes {MOTORS} rotor speeds, got {len(omega_rad_s)}")
        out, slots, command_for, disarm = self._out, self.slot_of_motor, \
            self.calibration.command_for, self._disarm
        for motor in range(MOTORS):
            w = omega_rad_s[motor]
            # w - w is 0 for every finite number and NaN for NaN and +-inf
            out[slots[motor]] = command_for(w) if w - w == 0.0 else disarm
        self._send(out)

    def write_commands(self, commands: Sequence[float]) -> None:
        """Raw commands in the back-end's unit, motors 1-4, bypassing the calibration (ESC
        throttle-range calibration, bench tests). Armed only; each command must lie in the
        unit's range or be the disarm value."""
        if self._state is not ArmState.ARMED:
            raise RuntimeError(f"{self.uri}: raw commands need the driver armed "
                               f"(it is {self._state.value})")
        if len(commands) != MOTORS:
            raise ValueError(f"write_commands() takes {MOTORS} commands, got {len(commands)}")
        low, high = UNIT_RANGE[self.unit]
        for motor, command in enumerate(commands):
            if command != self._disarm and not (math.isfinite(command) and low <= command <= high):
                raise ValueError(f"motor {motor + 1}: command {command!r} outside "
                                 f"{low:g}..{high:g} {self.unit.value}")
            self._out[self.slot_of_motor[motor]] = float(command)
        self._send(self._out)

    def rotor_speeds(self) -> tuple[float, float, float, float] | None:
        measured = self.backend.rotor_speeds()
        if measured is None:
            return None
        return tuple(measured[s] for s in self.slot_of_motor)

    def special_command(self, command, motors: Sequence[int] = (1, 2, 3, 4)) -> None:
        """A back-end special command (DShot: spin direction, 3D mode, save, beacon) to the
        given motors (1-4); refused unless disarmed."""
        if self._state is not ArmState.DISARMED:
            raise RuntimeError(f"{self.uri}: special commands only while disarmed "
                               f"(the driver is {self._state.value})")
        send = getattr(self.backend, "send_command", None)
        if send is None:
            raise ValueError(f"{self.uri}: this driver has no special commands")
        for motor in motors:
            if motor not in (1, 2, 3, 4):
                raise ValueError(f"motors are numbered 1-4, got {motor!r}")
        send(command, tuple(self.slot_of_motor[m - 1] for m in motors))
        self._send(self._disarm_out)

    # --- safe exit ---------------------------------------------------------------------

    def __enter__(self) -> MotorOutput:
        self._install_sigterm()
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def _install_sigterm(self) -> None:
        if self._sigterm_installed or threading.current_thread() is not threading.main_thread():
            return
        self._previous_sigterm = signal.signal(signal.SIGTERM, self._on_sigterm)
        self._sigterm_installed = True

    def _restore_sigterm(self) -> None:
        if not self._sigterm_installed:
            return
        self._sigterm_installed = False
        if threading.current_thread() is threading.main_thread() \
                and signal.getsignal(signal.SIGTERM) == self._on_sigterm:
            signal.signal(signal.SIGTERM, self._previous_sigterm or signal.SIG_DFL)

    def _on_sigterm(self, signum, frame) -> None:
        self._terminated = True
        try:
            if self._state is ArmState.ARMED:
                self._state = ArmState.DISARMED
                self._out[:] = self._disarm_out
            if not self._busy and self._state is not ArmState.CLOSED:
                self._send(self._disarm_out)     # not inside an output: send it now
            log.warning("%s: SIGTERM: motors to the disarm value", self.uri)
        finally:
            previous = self._previous_sigterm
            if callable(previous):
                previous(signum, frame)
            elif previous != signal.SIG_IGN:
                if self._busy:      # never cut an output in half (a pipelined back-end would lose
                    self._exit_pending = 128 + signum     # count of its replies): exit when it returns
                else:
                    raise SystemExit(128 + signum)
