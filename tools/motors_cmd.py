"""Test the motors on the bench: spin one, spin each in turn, or calibrate PWM ESCs.

Like PX4's actuator test or Betaflight's motor tab. REMOVE THE PROPELLERS FIRST: every
action asks you to confirm that they are off (`--yes` skips the question, for scripts).
The motors stay at the disarm value on Ctrl-C, on SIGTERM and on any error. Every number is
checked before anything is armed: --seconds 0-60, --ramp 0-10, --rate 10-1000 (so a ramp is
at most 10 000 writes), --step-seconds 0-60, --speed finite and within the calibration.

  test       one motor, ramped up to --speed, held --seconds, ramped down
  order      motors 1-4 in turn, so that you can check SPEC §2's order and spin
             directions (1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW)
  calibrate  the ESC throttle-range calibration of PWM ESCs: maximum pulse with the battery
             unplugged, plug it in, wait for the beeps, then the minimum pulse

example:
  quad motors test --driver 'pwm+pigpio://17,18,27,22?rate=400' --motor 1 --speed 200 --seconds 2
  quad motors order --driver 'dshot+serial:///dev/ttyACM0?bidir=1' --speed 150
  quad motors calibrate --driver 'pwm+pigpio://17,18,27,22'
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from drivers import open_driver
from drivers.interface import UNIT_RANGE, Unit
from drivers.output import MOTOR_NAMES, MOTOR_SPIN, MotorOutput

NAN = math.nan

# The bounds of the numeric options, checked before a motor is armed (`check_arguments`): a
# bench test is short, and the write rate keeps DShot's failsafe (100 ms by default) fed
# without flooding a back-end.
MAX_SECONDS = 60.0
"""--seconds: the longest time at speed per motor [s]."""
MAX_RAMP_S = 10.0
"""--ramp: the longest ramp up or down [s]."""
MIN_RATE_HZ, MAX_RATE_HZ = 10.0, 1000.0
"""--rate: writes per second."""
MAX_RAMP_STEPS = round(MAX_RAMP_S * MAX_RATE_HZ)
"""The most writes of one ramp (--ramp × --rate at their bounds)."""
MAX_STEP_SECONDS = 60.0
"""--step-seconds: the longest calibration wait [s] (the first one is at full throttle)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=("test", "order", "calibrate"), metavar="ACTION",
                        help="test (one motor), order (motors 1-4 in turn) or calibrate (PWM ESC "
                             "throttle range)")
    parser.add_argument("--driver", required=True, metavar="URI",
                        help="driver URI, e.g. 'pwm+pigpio://17,18,27,22?rate=400' or 'dry-run://' "
                             "(the table is in docs/drivers.md)")
    parser.add_argument("--calibration", metavar="YAML",
                        help="motor_calibration.yaml (default: the driver's bundled default)")
    parser.add_argument("--motor", type=int, choices=(1, 2, 3, 4), help="test: the motor (SPEC §2)")
    parser.add_argument("--speed", type=float, metavar="RAD_S",
                        help="rotor speed to spin at [rad/s] (test: required; order: default "
                             "the calibration's minimum + 10 %% of its range)")
    parser.add_argument("--seconds", type=float, default=2.0, metavar="S",
                        help=f"time at speed per motor, 0 to {MAX_SECONDS:g} (default: 2)")
    parser.add_argument("--ramp", type=float, default=1.0, metavar="S",
                        help=f"ramp time up and down, 0 to {MAX_RAMP_S:g} (default: 1)")
    parser.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                        help=f"writes per second, {MIN_RATE_HZ:g} to {MAX_RATE_HZ:g} (default: 50)")
    parser.add_argument("--step-seconds", type=float, default=None, metavar="S",
                        help="calibrate: with --yes, wait this long instead of asking for Enter, "
                             f"0 to {MAX_STEP_SECONDS:g} (default: ask)")
    parser.add_argument("--yes", action="store_true",
                        help="do not ask for confirmation (propellers are off)")


def _confirm(question: str, args: argparse.Namespace) -> None:
    if args.yes:
        print(f"{question} -- yes (--yes)")
        return
    if not sys.stdin.isatty():
        raise ValueError("no terminal to confirm on: pass --yes once the propellers are off")
    answer = input(f"{question} [y/N] ").strip().lower()
    if answer not in ("y", "yes"):
        raise ValueError("not confirmed; nothing was spun")


def _wait(prompt: str, args: argparse.Namespace) -> None:
    if args.yes and args.step_seconds is not None:
        print(f"{prompt} (waiting {args.step_seconds:g} s)")
        time.sleep(args.step_seconds)
        return
    if not sys.stdin.isatty():
        raise ValueError("calibrate needs a terminal, or --yes with --step-seconds")
    input(f"{prompt} -- press Enter ")


class _Ticker:
    """Writes at a fixed rate."""

    def __init__(self, motors: MotorOutput, rate_hz: float):
        _check_range("--rate", rate_hz, MIN_RATE_HZ, MAX_RATE_HZ, "Hz")
        self.motors, self.period = motors, 1.0 / rate_hz
        self.next = time.monotonic()

    def hold(self, speeds: list[float], seconds: float) -> None:
        """Write `speeds` every period for `seconds`: one deadline, on the monotonic clock."""
        if not 0.0 <= seconds <= MAX_SECONDS:          # also refuses NaN
            raise ValueError(f"cannot hold the motors for {seconds:g} s (0 to {MAX_SECONDS:g})")
        end = time.monotonic() + seconds
        while True:
            self.motors.write(speeds)
            self.next += self.period
            now = time.monotonic()
            if not now < end:
                return
            time.sleep(max(0.0, min(self.next, end) - now))

    def ramp(self, motor: int, start: float, stop: float, seconds: float) -> None:
        steps = max(1, round(seconds / self.period))
        if steps > MAX_RAMP_STEPS:
            raise ValueError(f"a ramp of {steps} writes is more than {MAX_RAMP_STEPS}")
        for k in range(1, steps + 1):
            speeds = [NAN] * 4
            speeds[motor - 1] = start + (stop - start) * k / steps
            self.hold(speeds, self.period)


def _spin(ticker: _Ticker, motor: int, speed: float, args: argparse.Namespace) -> None:
    motors = ticker.motors
    low = motors.calibration.omega_min
    print(f"motor {motor} ({MOTOR_NAMES[motor - 1]}, should turn {MOTOR_SPIN[motor - 1]} seen "
          f"from above): ramping to {speed:.0f} rad/s")
    ticker.ramp(motor, low, speed, args.ramp)
    held = [NAN] * 4
    held[motor - 1] = speed
    ticker.hold(held, args.seconds)
    command = motors.commands[motor - 1]
    measured = motors.rotor_speeds()
    shown = "" if measured is None else f", telemetry {measured[motor - 1]:.0f} rad/s"
    print(f"motor {motor}: held {speed:.0f} rad/s for {args.seconds:g} s "
          f"(command {command:.1f} {motors.unit.value}{shown})")
    ticker.ramp(motor, speed, low, args.ramp)
    ticker.hold([NAN] * 4, ticker.period)


def _check_speed(motors: MotorOutput, speed: float) -> float:
    cal = motors.calibration
    if not math.isfinite(speed) or not cal.omega_min <= speed <= cal.omega_max:
        raise ValueError(f"--speed {speed:g} outside the calibrated range "
                         f"{cal.omega_min:g}..{cal.omega_max:g} rad/s")
    return speed


def _check_range(option: str, value: float, low: float, high: float, unit: str) -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{option} {value:g}: must be a finite number from {low:g} to {high:g} {unit}")


def check_arguments(args: argparse.Namespace) -> None:
    """Every numeric option finite and within its bounds, before a driver is opened."""
    _check_range("--seconds", args.seconds, 0.0, MAX_SECONDS, "s")
    _check_range("--ramp", args.ramp, 0.0, MAX_RAMP_S, "s")
    _check_range("--rate", args.rate, MIN_RATE_HZ, MAX_RATE_HZ, "Hz")
    if args.step_seconds is not None:
        _check_range("--step-seconds", args.step_seconds, 0.0, MAX_STEP_SECONDS, "s")
    if args.speed is not None and not math.isfinite(args.speed):
        raise ValueError(f"--speed {args.speed:g}: must be a finite rotor speed [rad/s]")


def _calibrate(motors: MotorOutput, args: argparse.Namespace) -> None:
    if motors.unit is not Unit.PWM_US:
        raise ValueError(f"{motors.uri}: throttle-range calibration is for PWM ESCs; DShot ESCs "
                         "and the simulator need none")
    low, high = UNIT_RANGE[Unit.PWM_US]
    _confirm("ESC calibration sends FULL THROTTLE. Propellers off and the battery UNPLUGGED?", args)
    motors.arm()
    motors.write_commands([high] * 4)
    print(f"sending {high:.0f} us (maximum) to all four ESCs")
    _wait("plug in the battery now and wait for the ESCs' 'maximum' beeps", args)
    motors.write_commands([low] * 4)
    print(f"sending {low:.0f} us (minimum) to all four ESCs")
    _wait("wait for the confirmation beeps", args)
    motors.disarm()
    print("ESC throttle range set: 1000-2000 us; motors disarmed")


def run(args: argparse.Namespace) -> int:
    check_arguments(args)
    if args.action == "test" and (args.motor is None or args.speed is None):
        raise ValueError("test needs --motor and --speed")
    extra = {"calibration": args.calibration} if args.calibration else {}
    with open_driver(args.driver, **extra) as motors:
        print(f"driver: {motors.backend.description}; calibration {motors.calibration.path}")
        if args.action == "calibrate":
            _calibrate(motors, args)
            return 0
        cal = motors.calibration
        speed = args.speed if args.speed is not None else \
            cal.omega_min + 0.1 * (cal.omega_max - cal.omega_min)
        speed = _check_speed(motors, speed)
        _confirm("Propellers OFF and the vehicle held down?", args)
        ticker = _Ticker(motors, args.rate)
        motors.arm()
        for motor in ([args.motor] if args.action == "test" else [1, 2, 3, 4]):
            _spin(ticker, motor, speed, args)
        motors.disarm()
        print("done; motors disarmed")
    return 0
