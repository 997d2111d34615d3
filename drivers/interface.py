"""The motor-driver interface the flight runtime uses, and the small back-end protocol
each output technology implements.

`MotorDriver` is what `open_driver(uri)` returns (a `drivers.output.MotorOutput`): four
rotor speeds in, SPEC §2 motor order, once per tick. A `Backend` only turns commands in
its own unit (PWM microseconds, DShot values, rad/s) into signals; clamping, NaN handling,
arming, motor order and the safe exit live once, in `MotorOutput`.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import Enum
from typing import Protocol, runtime_checkable


class ArmState(Enum):
    """Where a driver is: DISARMED outputs the disarm value whatever is written; ARMED
    outputs the commanded speeds; CLOSED has released its hardware (at the disarm value)."""

    DISARMED = "disarmed"
    ARMED = "armed"
    CLOSED = "closed"


class Unit(Enum):
    """The command a back-end understands (and the `unit:` of a motor_calibration.yaml)."""

    PWM_US = "pwm_us"                  # standard ESC pulse width, 1000-2000 us
    DSHOT_THROTTLE = "dshot_throttle"  # DShot value, 48-2047 (0 = motor stop)
    RAD_S = "rad_s"                    # rotor speed itself (the simulator)


class DriverFault(OSError):
    """The motor hardware, or the daemon or process between it and us, failed or cannot be
    reached: not a configuration error, so restarting may fix it (the flight runtime exits
    with its fault status, which systemd restarts)."""


# The range of commands a calibration may use, per unit (the disarm value lies outside).
UNIT_RANGE = {Unit.PWM_US: (1000.0, 2000.0), Unit.DSHOT_THROTTLE: (48.0, 2047.0),
              Unit.RAD_S: (0.0, 1e5)}


@runtime_checkable
class MotorDriver(Protocol):
    """Four motors behind one interface; the runtime calls `write` once per tick."""

    @property
    def state(self) -> ArmState: ...

    def arm(self) -> None:
        """Start passing commanded speeds through."""

    def write(self, omega_rad_s: Sequence[float]) -> None:
        """Four rotor speeds [rad/s], motors 1-4 (SPEC §2). Clamped to the calibrated range;
        NaN or inf, or any write while disarmed, sends that motor's disarm value."""

    def disarm(self) -> None:
        """Send the disarm value to every motor and stop passing speeds through."""

    def close(self) -> None:
        """Disarm and release the hardware; idempotent."""

    def rotor_speeds(self) -> tuple[float, float, float, float] | None:
        """Measured rotor speeds [rad/s] (NaN where not known yet), or None when this driver
        has no telemetry."""


class Backend(Protocol):
    """One output technology. `output` gets one command per slot, in `unit`, already
    clamped and ordered; it runs every tick and should not allocate."""

    unit: Unit
    disarm_value: float                # the command meaning "motor stopped, disarmed"
    description: str                   # one line for logs and the motor test

    def output(self, commands: Sequence[float]) -> None: ...

    def close(self) -> None: ...

    def rotor_speeds(self) -> Sequence[float] | None:
        """Measured speeds per slot, or None without telemetry."""
        ...
