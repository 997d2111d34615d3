"""`dry-run://`: a back-end that drives nothing and records every output.

For the motor test without hardware and for tests: `records` holds (time [s], commands)
per output, commands in slot order and in the chosen unit (`pwm_us` by default, with the
PWM calibration; `dshot_throttle`; or `rad_s`, the identity). Bounded: the oldest records
go first once `maxlen` is reached.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import NamedTuple

from drivers.interface import Unit
from drivers.pwm import DISARM_US

DISARM = {Unit.PWM_US: DISARM_US, Unit.DSHOT_THROTTLE: 0.0, Unit.RAD_S: 0.0}


class Record(NamedTuple):
    t_s: float
    commands: tuple[float, ...]


class DryRunBackend:
    """Records instead of driving."""

    def __init__(self, unit: Unit = Unit.PWM_US, maxlen: int = 100_000,
                 clock: Callable[[], float] = time.monotonic):
        self.unit = Unit(unit)
        self.disarm_value = DISARM[self.unit]
        self.description = f"dry-run ({self.unit.value}), nothing is driven"
        self.records: deque[Record] = deque(maxlen=maxlen)
        self.closed = False
        self._clock = clock

    def output(self, commands: Sequence[float]) -> None:
        if self.closed:
            raise RuntimeError("dry-run back-end is closed")
        self.records.append(Record(self._clock(), tuple(commands)))

    def rotor_speeds(self) -> None:
        return None

    def close(self) -> None:
        self.closed = True
