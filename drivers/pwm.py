"""PWM signal timing shared by the three PWM back-ends (pigpio, sysfs, PCA9685).

Commands stay in standard-PWM microseconds (1000-2000, the unit of the calibration) for
every protocol; the back-end turns a command into the pulse its protocol sends:

| protocol     | pulse for a command c | disarm pulse | refresh rate |
|--------------|-----------------------|--------------|--------------|
| `pwm`        | c                     | 1000 us      | 50-490 Hz    |
| `oneshot125` | c / 8 (125-250 us)    | 125 us       | up to ~3.8 kHz (period >= 260 us) |

A pulse needs at least `MIN_GAP_US` of low line before the next one.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

DISARM_US = 1000.0            # in command units (standard-PWM microseconds)
MIN_GAP_US = 10.0


class PwmProtocol(Enum):
    STANDARD = "pwm"
    ONESHOT125 = "oneshot125"


_SCALE = {PwmProtocol.STANDARD: 1.0, PwmProtocol.ONESHOT125: 0.125}


@dataclass(frozen=True)
class PwmSignal:
    """The pulse train of one ESC output."""

    protocol: PwmProtocol = PwmProtocol.STANDARD
    """Standard PWM or OneShot125."""
    rate_hz: float = 50.0
    """Pulses per second."""

    def __post_init__(self) -> None:
        if not isinstance(self.protocol, PwmProtocol):
            object.__setattr__(self, "protocol", PwmProtocol(self.protocol))
        if self.protocol is PwmProtocol.STANDARD and not 50 <= self.rate_hz <= 490:
            raise ValueError(f"standard PWM runs at 50-490 Hz, got rate={self.rate_hz:g}")
        if self.rate_hz <= 0 or self.period_us - self.max_pulse_us < MIN_GAP_US:
            raise ValueError(f"{self.protocol.value} at {self.rate_hz:g} Hz: the period "
                             f"{self.period_us:.0f} us leaves no room after a "
                             f"{self.max_pulse_us:.0f} us pulse")

    @property
    def scale(self) -> float:
        return _SCALE[self.protocol]

    @property
    def period_us(self) -> float:
        return 1e6 / self.rate_hz

    @property
    def max_pulse_us(self) -> float:
        return 2000.0 * self.scale

    def pulse_us(self, command_us: float) -> float:
        """The pulse width sent for a command in standard-PWM microseconds."""
        return command_us * _SCALE[self.protocol]


DEFAULT_RATE_HZ = {PwmProtocol.STANDARD: 50.0, PwmProtocol.ONESHOT125: 1000.0}


def parse_signal(query: dict[str, str]) -> PwmSignal:
    """`protocol=` and `rate=` of a driver URI (default rate: 50 Hz, OneShot125 1 kHz)."""
    try:
        protocol = PwmProtocol(query.get("protocol", "pwm"))
    except ValueError:
        raise ValueError(f"protocol={query['protocol']!r}: use one of "
                         f"{', '.join(p.value for p in PwmProtocol)}") from None
    rate = float(query["rate"]) if "rate" in query else DEFAULT_RATE_HZ[protocol]
    return PwmSignal(protocol, rate)
