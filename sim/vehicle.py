"""vehicle.yaml: the one file format for a vehicle (SPEC §3), loaded and validated.

Every tool reads a vehicle through `load_vehicle`; a bad file fails here, naming the
key and the file, rather than as a strange flight later. The fields carry their bounds
and units (schema.param); `schema.load` reads them, the actuator by its `kind:`.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from schema import POSITIVE, ConfigError, Invalid, load, param, read_yaml
from sim.effects import Effects, parse_effects


def _named(value: str) -> None:
    if not value:
        raise Invalid("must be a non-empty string")


def _rotor_speed(value: float) -> None:
    if value < 0:
        raise Invalid("a rotor speed cannot be negative", value)


def _thrust_poly(value: Any) -> tuple[float, float, float]:
    if (not isinstance(value, (list, tuple)) or len(value) != 3
            or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in value)):
        raise Invalid("must be three finite numbers [c0, c1, c2]")
    return tuple(float(c) for c in value)


def _inertia(value: Any) -> tuple[float, float, float]:
    if (not isinstance(value, (list, tuple)) or len(value) != 3
            or not all(isinstance(i, (int, float)) and math.isfinite(i) and i > 0 for i in value)):
        raise Invalid("must be three positive numbers [Ixx, Iyy, Izz]")
    return tuple(float(i) for i in value)


def _spin(value: Any) -> tuple[int, int, int, int]:
    if not isinstance(value, (list, tuple)) or len(value) != 4 or any(s not in (1, -1) for s in value):
        raise Invalid("must be four values, each +1 or -1")
    if sum(value) != 0:
        raise Invalid("two rotors must spin each way")
    return tuple(int(s) for s in value)


@dataclass(frozen=True)
class RadSActuator:
    """Commands are rotor speeds [rad/s]: T_i = ct Ω_i², Q_i = cτ Ω_i²."""

    thrust_coeff: float = param(**POSITIVE, unit="N/(rad/s)²", doc="ct")
    torque_coeff: float = param(**POSITIVE, unit="N m/(rad/s)²", doc="cτ")
    min: float = param(check=_rotor_speed, unit="rad/s", doc="lowest command the motor accepts")
    max: float = param(unit="rad/s", doc="highest command the motor accepts")
    kind: str = "rad_s"

    def thrust(self, cmd: np.ndarray) -> np.ndarray:
        return self.thrust_coeff * cmd * cmd

    def torque_per_thrust(self) -> float:
        return self.torque_coeff / self.thrust_coeff

    def command_for_thrust(self, thrust: np.ndarray) -> np.ndarray:
        """Inverse of `thrust`, clipped to the command range."""
        omega = np.sqrt(np.maximum(thrust, 0.0) / self.thrust_coeff)
        return np.clip(omega, self.min, self.max)


@dataclass(frozen=True)
class ThrustPolyActuator:
    """Normalised or PWM commands m: T_i = c0 + c1 m + c2 m², Q_i = k T_i."""

    thrust_poly: tuple[float, float, float] = param(parse=_thrust_poly, unit="N, N/unit, N/unit²",
                                                    doc="(c0, c1, c2)")
    torque_per_thrust_m: float = param(**POSITIVE, unit="m",
                                       doc="k: yaw reaction torque per newton of thrust")
    min: float = param(unit="actuator unit", doc="lowest command")
    max: float = param(unit="actuator unit", doc="highest command")
    kind: str = "thrust_poly"

    def thrust(self, cmd: np.ndarray) -> np.ndarray:
        c0, c1, c2 = self.thrust_poly
        return c0 + cmd * (c1 + c2 * cmd)

    def torque_per_thrust(self) -> float:
        return self.torque_per_thrust_m

    def command_for_thrust(self, thrust: np.ndarray) -> np.ndarray:
        """Inverse of `thrust` on its increasing branch, clipped to the command range."""
        c0, c1, c2 = self.thrust_poly
        if c2 == 0.0:
            cmd = (thrust - c0) / c1
        else:
            disc = np.maximum(c1 * c1 - 4.0 * c2 * (c0 - thrust), 0.0)
            cmd = (-c1 + np.sqrt(disc)) / (2.0 * c2)
        return np.clip(cmd, self.min, self.max)


Actuator = RadSActuator | ThrustPolyActuator


@dataclass(frozen=True)
class Vehicle:
    """The parameters of one quadcopter, as in vehicle.yaml (SPEC §3)."""

    name: str = param(allow_empty=True, check=_named, doc="the vehicle's name")
    mass_kg: float = param(**POSITIVE, unit="kg", doc="total take-off mass")
    arm_m: float = param(**POSITIVE, unit="m", doc="distance of each rotor to the body x and y axes")
    inertia_kgm2: tuple[float, float, float] = param(parse=_inertia, unit="kg m²",
                                                     doc="diagonal Ixx, Iyy, Izz of the nominal model")
    gravity_mps2: float = param(**POSITIVE, unit="m/s²", doc="gravitational acceleration")
    spin: tuple[int, int, int, int] = param(parse=_spin, doc="spin seen from above per motor, +1 "
                                                             "counter-clockwise (SPEC §2 motor order)")
    actuator: Actuator = param(doc="how commands become thrust and torque (rad_s or thrust_poly)")
    effects: Effects = field(default_factory=Effects)
    """Extensions of the nominal model (SPEC §5); empty = nominal."""
    source: str = param("<memory>", from_file=False, doc="where the vehicle was read from, for messages")

    def hover_command(self) -> float:
        """The per-motor command whose thrust carries the vehicle's weight."""
        return float(self.actuator.command_for_thrust(np.array(self.mass_kg * self.gravity_mps2 / 4)))

    def to_mapping(self) -> dict[str, Any]:
        """The vehicle as plain YAML data; `load_vehicle` reads it back unchanged."""
        act = self.actuator
        if isinstance(act, RadSActuator):
            actuator = {"kind": "rad_s", "thrust_coeff": act.thrust_coeff,
                        "torque_coeff": act.torque_coeff, "min": act.min, "max": act.max}
        else:
            actuator = {"kind": "thrust_poly", "thrust_poly": list(act.thrust_poly),
                        "torque_per_thrust_m": act.torque_per_thrust_m, "min": act.min, "max": act.max}
        return {
            "name": self.name,
            "mass_kg": self.mass_kg,
            "arm_m": self.arm_m,
            "inertia_kgm2": list(self.inertia_kgm2),
            "gravity_mps2": self.gravity_mps2,
            "spin": list(self.spin),
            "actuator": actuator,
            "effects": self.effects.to_mapping(),
        }

    def canonical_yaml(self) -> str:
        """Key-sorted YAML, the text `sha256` is taken of (SPEC §8 `vehicle_sha256`)."""
        return yaml.safe_dump(self.to_mapping(), sort_keys=True)

    def sha256(self) -> str:
        return hashlib.sha256(self.canonical_yaml().encode()).hexdigest()


ACTUATORS = {"rad_s": RadSActuator, "thrust_poly": ThrustPolyActuator}
"""The actuator models by their `kind:`."""


def _parse_actuator(data: Any, source: str) -> Actuator:
    if not isinstance(data, Mapping):
        raise ConfigError(source, "actuator", data, "must be a mapping")
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in ACTUATORS:
        raise ConfigError(source, "actuator.kind", kind, "must be 'rad_s' or 'thrust_poly'")
    actuator = load(ACTUATORS[kind], data, source, "actuator.")
    if isinstance(actuator, ThrustPolyActuator):
        c0, c1, c2 = actuator.thrust_poly
        slopes = (c1 + 2 * c2 * actuator.min, c1 + 2 * c2 * actuator.max)
        if min(slopes) < 0 or max(slopes) <= 0:
            raise ConfigError(source, "actuator.thrust_poly", list(data["thrust_poly"]),
                              "thrust must increase with the command over [min, max]")
    if actuator.min >= actuator.max:
        raise ConfigError(source, "actuator.min", actuator.min,
                          f"must be below actuator.max ({actuator.max})")
    return actuator


def parse_vehicle(data: Any, source: str = "<memory>") -> Vehicle:
    """Validate plain YAML data as a vehicle; errors name the key and `source`."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, "<top level>", type(data).__name__, "a vehicle file must be a mapping")
    readers = {"actuator": _parse_actuator, "effects": lambda raw, src: parse_effects(raw or {}, src)}
    return replace(load(Vehicle, data, source, readers=readers), source=source)


def load_vehicle(path: str | Path) -> Vehicle:
    """Read and validate a vehicle.yaml."""
    return parse_vehicle(*read_yaml(path))


def save_vehicle(vehicle: Vehicle, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(vehicle.to_mapping(), sort_keys=False))


BUNDLED = Path(__file__).parent / "vehicles"


def bundled_vehicle(name: str) -> Path:
    """Path of a vehicle shipped with the package (`thesis`, `crazyflie21`)."""
    return BUNDLED / f"{name}.yaml"
