"""vehicle.yaml: the one file format for a vehicle (SPEC §3), loaded and validated.

Every tool reads a vehicle through `load_vehicle`; a bad file fails here, naming the
key and the file, rather than as a strange flight later.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from schema.errors import ConfigError, check_keys, positive, read_yaml, real
from sim.effects import Effects, parse_effects

VEHICLE_KEYS = ("name", "mass_kg", "arm_m", "inertia_kgm2", "gravity_mps2", "spin", "actuator")


@dataclass(frozen=True)
class RadSActuator:
    """Commands are rotor speeds [rad/s]: T_i = ct Ω_i², Q_i = cτ Ω_i²."""

    thrust_coeff: float
    """ct [N/(rad/s)²]."""
    torque_coeff: float
    """cτ [N m/(rad/s)²]."""
    min: float
    """Lowest command the motor accepts [rad/s]."""
    max: float
    """Highest command the motor accepts [rad/s]."""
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

    thrust_poly: tuple[float, float, float]
    """(c0 [N], c1 [N/unit], c2 [N/unit²])."""
    torque_per_thrust_m: float
    """k [m]: yaw reaction torque per newton of thrust."""
    min: float
    """Lowest command [actuator unit]."""
    max: float
    """Highest command [actuator unit]."""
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

    name: str
    mass_kg: float
    """Total take-off mass."""
    arm_m: float
    """Distance of each rotor to the body x and y axes."""
    inertia_kgm2: tuple[float, float, float]
    """Diagonal Ixx, Iyy, Izz of the nominal model."""
    gravity_mps2: float
    spin: tuple[int, int, int, int]
    """Spin seen from above per motor, +1 counter-clockwise (SPEC §2 motor order)."""
    actuator: Actuator
    effects: Effects = field(default_factory=Effects)
    """Extensions of the nominal model (SPEC §5); empty = nominal."""
    source: str = "<memory>"
    """Where the vehicle was read from, for error messages."""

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


def _parse_actuator(data: Any, source: str) -> Actuator:
    if not isinstance(data, Mapping):
        raise ConfigError(source, "actuator", data, "must be a mapping")
    kind = data.get("kind")
    common = ("kind", "min", "max")
    if kind == "rad_s":
        keys = common + ("thrust_coeff", "torque_coeff")
        check_keys(data, keys, keys, source, "actuator.")
        actuator: Actuator = RadSActuator(
            thrust_coeff=positive(data, "thrust_coeff", source, "actuator."),
            torque_coeff=positive(data, "torque_coeff", source, "actuator."),
            min=real(data, "min", source, "actuator."),
            max=real(data, "max", source, "actuator."),
        )
        if actuator.min < 0:
            raise ConfigError(source, "actuator.min", actuator.min, "a rotor speed cannot be negative")
    elif kind == "thrust_poly":
        keys = common + ("thrust_poly", "torque_per_thrust_m")
        check_keys(data, keys, keys, source, "actuator.")
        poly = data["thrust_poly"]
        if (not isinstance(poly, (list, tuple)) or len(poly) != 3
                or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in poly)):
            raise ConfigError(source, "actuator.thrust_poly", poly,
                              "must be three finite numbers [c0, c1, c2]")
        actuator = ThrustPolyActuator(
            thrust_poly=tuple(float(c) for c in poly),
            torque_per_thrust_m=positive(data, "torque_per_thrust_m", source, "actuator."),
            min=real(data, "min", source, "actuator."),
            max=real(data, "max", source, "actuator."),
        )
        c0, c1, c2 = actuator.thrust_poly
        slopes = (c1 + 2 * c2 * actuator.min, c1 + 2 * c2 * actuator.max)
        if min(slopes) < 0 or max(slopes) <= 0:
            raise ConfigError(source, "actuator.thrust_poly", list(poly),
                              "thrust must increase with the command over [min, max]")
    else:
        raise ConfigError(source, "actuator.kind", kind, "must be 'rad_s' or 'thrust_poly'")
    if actuator.min >= actuator.max:
        raise ConfigError(source, "actuator.min", actuator.min,
                          f"must be below actuator.max ({actuator.max})")
    return actuator


def parse_vehicle(data: Any, source: str = "<memory>") -> Vehicle:
    """Validate plain YAML data as a vehicle; errors name the key and `source`."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, "<top level>", type(data).__name__, "a vehicle file must be a mapping")
    check_keys(data, VEHICLE_KEYS + ("effects",), VEHICLE_KEYS, source)
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise ConfigError(source, "name", name, "must be a non-empty string")
    inertia = data["inertia_kgm2"]
    if (not isinstance(inertia, (list, tuple)) or len(inertia) != 3
            or not all(isinstance(i, (int, float)) and math.isfinite(i) and i > 0 for i in inertia)):
        raise ConfigError(source, "inertia_kgm2", inertia, "must be three positive numbers [Ixx, Iyy, Izz]")
    spin = data["spin"]
    if not isinstance(spin, (list, tuple)) or len(spin) != 4 or any(s not in (1, -1) for s in spin):
        raise ConfigError(source, "spin", spin, "must be four values, each +1 or -1")
    if sum(spin) != 0:
        raise ConfigError(source, "spin", spin, "two rotors must spin each way")
    return Vehicle(
        name=name,
        mass_kg=positive(data, "mass_kg", source),
        arm_m=positive(data, "arm_m", source),
        inertia_kgm2=tuple(float(i) for i in inertia),
        gravity_mps2=positive(data, "gravity_mps2", source),
        spin=tuple(int(s) for s in spin),
        actuator=_parse_actuator(data["actuator"], source),
        effects=parse_effects(data.get("effects") or {}, source),
        source=source,
    )


def load_vehicle(path: str | Path) -> Vehicle:
    """Read and validate a vehicle.yaml."""
    return parse_vehicle(*read_yaml(path))


def save_vehicle(vehicle: Vehicle, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(vehicle.to_mapping(), sort_keys=False))


BUNDLED = Path(__file__).parent / "vehicles"


def bundled_vehicle(name: str) -> Path:
    """Path of a vehicle shipped with the package (`thesis`, `crazyflie21`)."""
    return BUNDLED / f"{name}.yaml"
