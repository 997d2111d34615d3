"""The catalogue of model extensions ("effects", SPEC §5): names, parameters, validation.

One table, `CATALOGUE`, maps each name to a frozen dataclass of its parameters. The
simulator injects them, the discrepancy tool fits them, vehicle.yaml stores them under
`effects:` — all by these names. The physics of each lives in `sim.dynamics`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sim.errors import ConfigError, check_keys, non_negative, positive, real


@dataclass(frozen=True)
class Drag:
    """F_b = −D v_b − C ⊙ |v_b| ⊙ v_b, D = diag(d_xy, d_xy, d_z), C = diag(c_xy, c_xy, c_z)."""

    d_xy: float = 0.0
    """Linear drag in the body x-y plane [N s/m]."""
    d_z: float = 0.0
    """Linear drag along body z [N s/m]."""
    c_xy: float = 0.0
    """Quadratic drag in the body x-y plane [N s²/m²]."""
    c_z: float = 0.0
    """Quadratic drag along body z [N s²/m²]."""


@dataclass(frozen=True)
class MotorLag:
    """First-order rotor response dΩ/dt = (Ω_cmd − Ω)/τ; the rotor speed becomes a state."""

    tau_s: float = 0.0
    """Time constant [s]."""


@dataclass(frozen=True)
class GroundEffect:
    """T_i ← T_i / (1 − (R / 4h_i)²), h_i the rotor's height, clamped at h_i ≥ R/2."""

    rotor_radius_m: float = 0.0


@dataclass(frozen=True)
class ThrustGain:
    """All rotor thrusts and torques scaled by k."""

    k: float = 1.0


@dataclass(frozen=True)
class MotorImbalance:
    """Thrust and torque of one motor scaled by k (a weak or strong motor)."""

    motor: int = 1
    """Motor number 1–4, SPEC §2 order."""
    k: float = 1.0


@dataclass(frozen=True)
class ComOffset:
    """Centre of mass displaced from the rotor centre, body frame: τ_b = (dy T, −dx T, 0)."""

    dx_m: float = 0.0
    dy_m: float = 0.0


@dataclass(frozen=True)
class Inertia:
    """The true diagonal inertia, where it differs from the nominal one; None keeps nominal."""

    ixx: float | None = None
    iyy: float | None = None
    izz: float | None = None


@dataclass(frozen=True)
class ExternalForce:
    """A constant force in the world frame (steady wind without drag, a tether) [N]."""

    fx_n: float = 0.0
    fy_n: float = 0.0
    fz_n: float = 0.0


@dataclass(frozen=True)
class BatterySag:
    """Thrust and torque scaled by 1 − s t, or by (vbat / v_ref)² when vbat is known."""

    s_per_s: float | None = None
    """Linear loss of thrust per second of flight [1/s]."""
    v_ref: float | None = None
    """Voltage at which the actuator coefficients hold [V]."""


CATALOGUE: dict[str, type] = {
    "drag": Drag,
    "motor_lag": MotorLag,
    "ground_effect": GroundEffect,
    "thrust_gain": ThrustGain,
    "motor_imbalance": MotorImbalance,
    "com_offset": ComOffset,
    "inertia": Inertia,
    "external_force": ExternalForce,
    "battery_sag": BatterySag,
}

NO_EFFECT = "none"


@dataclass(frozen=True)
class Effects:
    """The effects a vehicle carries; a field left at None is absent."""

    drag: Drag | None = None
    motor_lag: MotorLag | None = None
    ground_effect: GroundEffect | None = None
    thrust_gain: ThrustGain | None = None
    motor_imbalance: MotorImbalance | None = None
    com_offset: ComOffset | None = None
    inertia: Inertia | None = None
    external_force: ExternalForce | None = None
    battery_sag: BatterySag | None = None

    def names(self) -> list[str]:
        return [f.name for f in dataclasses.fields(self) if getattr(self, f.name) is not None]

    def to_mapping(self) -> dict[str, dict[str, Any]]:
        out = {}
        for name in self.names():
            params = dataclasses.asdict(getattr(self, name))
            out[name] = {k: v for k, v in params.items() if v is not None}
        return out

    def with_effect(self, name: str, **params: Any) -> Effects:
        """A copy with effect `name` added or replaced (parameters validated)."""
        return dataclasses.replace(self, **{name: parse_effect(name, params, "<with_effect>")})


def _validate(name: str, effect: Any, source: str) -> None:
    """Sign and range checks that the dataclass types cannot express."""
    key = f"effects.{name}."
    if name == "drag":
        for f in ("d_xy", "d_z", "c_xy", "c_z"):
            non_negative(dataclasses.asdict(effect), f, source, key)
    elif name == "motor_lag":
        positive(dataclasses.asdict(effect), "tau_s", source, key)
    elif name == "ground_effect":
        positive(dataclasses.asdict(effect), "rotor_radius_m", source, key)
    elif name in ("thrust_gain", "motor_imbalance"):
        positive(dataclasses.asdict(effect), "k", source, key)
        if name == "motor_imbalance" and effect.motor not in (1, 2, 3, 4):
            raise ConfigError(source, key + "motor", effect.motor, "must be a motor number 1-4")
    elif name == "inertia":
        given = {k: v for k, v in dataclasses.asdict(effect).items() if v is not None}
        if not given:
            raise ConfigError(source, f"effects.{name}", {}, "give at least one of ixx, iyy, izz")
        for f in given:
            positive(given, f, source, key)
    elif name == "battery_sag":
        given = {k: v for k, v in dataclasses.asdict(effect).items() if v is not None}
        if len(given) != 1:
            raise ConfigError(source, f"effects.{name}", given, "give exactly one of s_per_s, v_ref")
        if "s_per_s" in given:
            non_negative(given, "s_per_s", source, key)
        else:
            positive(given, "v_ref", source, key)


def parse_effect(name: str, params: Any, source: str) -> Any:
    if name not in CATALOGUE:
        raise ConfigError(source, f"effects.{name}", None,
                          f"unknown effect (known: {', '.join(CATALOGUE)})")
    if params is None:
        params = {}
    if not isinstance(params, Mapping):
        raise ConfigError(source, f"effects.{name}", params, "parameters must be a mapping")
    cls = CATALOGUE[name]
    fields = [f.name for f in dataclasses.fields(cls)]
    check_keys(params, fields, (), source, f"effects.{name}.")
    values = {}
    for key, value in params.items():
        if key == "motor":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(source, f"effects.{name}.motor", value, "must be an integer 1-4")
            values[key] = value
        else:
            values[key] = real(params, key, source, f"effects.{name}.")
    effect = cls(**values)
    _validate(name, effect, source)
    return effect


def parse_effects(data: Any, source: str) -> Effects:
    """Validate the `effects:` mapping of a vehicle file."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, "effects", data, "must be a mapping of effect name to parameters")
    return Effects(**{name: parse_effect(name, params, source) for name, params in data.items()})
