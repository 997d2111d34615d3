"""`motor_calibration.yaml`: the measured map between a driver command and rotor speed.

Format (shared with the system-identification testbench fit that writes it):

    unit: pwm_us                          # or dshot_throttle
    command: [1100, 1200, ..., 2000]      # driver command, strictly increasing
    omega_rad_s: [105.0, 180.2, ..., 748.9]   # rotor speed at each command, strictly increasing
    source: "quad sysid testbench bench.csv"  # optional, free text

Both lists are checked at load (same length, at least two points, finite, strictly
increasing, commands inside the unit's range); a bad file fails with the key, the value and
the file named. Between points the map is piecewise linear, both ways; outside it clamps
to the end points. The write path (`command_for`) is a bisection on Python floats: no numpy
call, no allocation.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field
from pathlib import Path

from drivers.interface import UNIT_RANGE, Unit
from sim.errors import ConfigError, read_yaml

CALIBRATIONS = Path(__file__).with_name("calibrations")
DEFAULTS = {Unit.PWM_US: CALIBRATIONS / "default_pwm.yaml",
            Unit.DSHOT_THROTTLE: CALIBRATIONS / "default_dshot.yaml"}
_KEYS = ("unit", "command", "omega_rad_s", "source")
_FILE_UNITS = (Unit.PWM_US, Unit.DSHOT_THROTTLE)


@dataclass(frozen=True)
class Calibration:
    """A monotone command <-> rotor-speed map."""

    unit: Unit
    """What `command` is: PWM microseconds, DShot values, or rad/s (the identity map)."""
    command: tuple[float, ...]
    """Driver commands, strictly increasing."""
    omega_rad_s: tuple[float, ...]
    """Rotor speed at each command [rad/s], strictly increasing."""
    source: str = ""
    """Where the numbers come from (free text)."""
    path: str = "<in memory>"
    """The file it was read from."""
    _slopes: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        slopes = tuple((c1 - c0) / (w1 - w0) for c0, c1, w0, w1 in
                       zip(self.command, self.command[1:], self.omega_rad_s, self.omega_rad_s[1:]))
        object.__setattr__(self, "_slopes", slopes)

    @property
    def omega_min(self) -> float:
        return self.omega_rad_s[0]

    @property
    def omega_max(self) -> float:
        return self.omega_rad_s[-1]

    def command_for(self, omega: float) -> float:
        """The command that gives rotor speed `omega`, clamped to the calibrated range."""
        w = self.omega_rad_s
        if omega <= w[0]:
            return self.command[0]
        if omega >= w[-1]:
            return self.command[-1]
        i = bisect_right(w, omega) - 1
        return self.command[i] + (omega - w[i]) * self._slopes[i]

    def omega_for(self, command: float) -> float:
        """The rotor speed a command gives, clamped to the calibrated range."""
        c, w = self.command, self.omega_rad_s
        if command <= c[0]:
            return w[0]
        if command >= c[-1]:
            return w[-1]
        i = bisect_right(c, command) - 1
        return w[i] + (command - c[i]) / self._slopes[i]

    @classmethod
    def identity(cls, omega_min: float, omega_max: float) -> Calibration:
        """Commands that are rotor speeds (the simulator), clamped to [min, max]."""
        if not 0 <= omega_min < omega_max or not math.isfinite(omega_max):
            raise ValueError(f"need 0 <= omega_min < omega_max, got {omega_min}, {omega_max}")
        pair = (float(omega_min), float(omega_max))
        return cls(Unit.RAD_S, pair, pair, "identity", "<identity>")


def _increasing(values, key: str, source: str, unit_range: tuple[float, float] | None) -> tuple:
    if not isinstance(values, list) or len(values) < 2:
        raise ConfigError(source, key, values, "must be a list of at least two numbers")
    out = []
    for i, value in enumerate(values):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(source, f"{key}[{i}]", value, "must be a finite number")
        if out and value <= out[-1]:
            raise ConfigError(source, f"{key}[{i}]", value,
                              f"must be greater than the value before it ({out[-1]!r}): "
                              "the list must be strictly increasing")
        if unit_range and not unit_range[0] <= value <= unit_range[1]:
            raise ConfigError(source, f"{key}[{i}]", value,
                              f"outside the unit's range {unit_range[0]:g}..{unit_range[1]:g}")
        out.append(float(value))
    return tuple(out)


def parse_calibration(data, source: str = "<motor_calibration>") -> Calibration:
    """Validate a parsed motor_calibration mapping."""
    if not isinstance(data, dict):
        raise ConfigError(source, "<top level>", None, "must be a mapping with keys "
                          + ", ".join(_KEYS))
    for key in data:
        if key not in _KEYS:
            raise ConfigError(source, str(key), None, f"unknown key (allowed: {', '.join(_KEYS)})")
    for key in ("unit", "command", "omega_rad_s"):
        if key not in data:
            raise ConfigError(source, key, None, "missing required key")
    try:
        unit = Unit(data["unit"])
    except ValueError:
        unit = None
    if unit not in _FILE_UNITS:
        raise ConfigError(source, "unit", data["unit"],
                          f"must be one of {', '.join(u.value for u in _FILE_UNITS)}")
    command = _increasing(data["command"], "command", source, UNIT_RANGE[unit])
    omega = _increasing(data["omega_rad_s"], "omega_rad_s", source, (0.0, math.inf))
    if len(command) != len(omega):
        raise ConfigError(source, "omega_rad_s", f"{len(omega)} values",
                          f"must have as many values as 'command' ({len(command)})")
    text = data.get("source", "")
    if not isinstance(text, str):
        raise ConfigError(source, "source", text, "must be text")
    return Calibration(unit, command, omega, text, source)


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a motor_calibration.yaml; a missing file is an error too."""
    return parse_calibration(*read_yaml(path))


def default_calibration(unit: Unit) -> Calibration:
    """The bundled calibration of the thesis drone for a unit (see the file's comments)."""
    return load_calibration(DEFAULTS[Unit(unit)])
