"""The catalogue of model extensions ("effects", SPEC §5): names, parameters, validation.

One table, `CATALOGUE`, maps each name to a frozen dataclass of its parameters. The
simulator injects them, the discrepancy tool fits them, vehicle.yaml stores them under
`effects:` — all by these names. The physics of each lives in `sim.dynamics`, except
`mocap_misalignment`, which acts on what is measured (`MocapMisalignment.measured`).

A parameter with a physical range carries it in its field's metadata (`min`, `max`,
`unit`): vehicle.yaml is checked against it, and the discrepancy tool searches within it
(`bounds`), so that one number says what is physically possible.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim import rotations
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


MOTOR_GAIN_RANGE = (0.5, 1.5)
"""A rotor giving less than half or more than 1.5× its modelled thrust is broken, not unequal."""
MOTOR_DELAY_MAX_S = 0.1
"""Radio, ESC and firmware latency together stay well below 0.1 s on a flyable vehicle."""
MISALIGNMENT_MAX_RAD = math.radians(10.0)
"""A motion-capture body frame more than 10° off the vehicle's is a mislabelled object."""


@dataclass(frozen=True)
class MotorGains:
    """Thrust and torque of motor i scaled by its own k_i (unequal rotors, propellers, ESCs)."""

    k: tuple[float, float, float, float] = field(
        default=(1.0, 1.0, 1.0, 1.0),
        metadata={"min": MOTOR_GAIN_RANGE[0], "max": MOTOR_GAIN_RANGE[1], "unit": ""})
    """One gain per motor, SPEC §2 order."""


@dataclass(frozen=True)
class TorqueBias:
    """A constant body torque τ_b = (tx, ty, tz) (a bent arm, a tilted motor mount, an asymmetric frame).

    Its physical bound depends on the vehicle (what the motors can cancel at hover):
    `torque_authority_nm`.
    """

    tx_nm: float = 0.0
    """Roll torque, body FRD x [N m]."""
    ty_nm: float = 0.0
    """Pitch torque, body y [N m]."""
    tz_nm: float = 0.0
    """Yaw torque, body z (down) [N m]."""


@dataclass(frozen=True)
class MotorDelay:
    """Dead time: the command issued at t acts on the motors (before any motor lag) from t + d."""

    delay_s: float = field(default=0.0, metadata={"min": 0.0, "max": MOTOR_DELAY_MAX_S, "unit": "s"})
    """d [s]."""


@dataclass(frozen=True)
class MocapMisalignment:
    """The measured body frame is the vehicle's turned by a fixed rotation: q_meas = q_true ⊗ q_m.

    q_m = q(roll, pitch, yaw), ZYX as every attitude of SPEC §2. A measurement effect: the
    dynamics are untouched; the simulator applies it to the poses it reports.
    """

    roll_rad: float = field(default=0.0, metadata={"min": -MISALIGNMENT_MAX_RAD,
                                                   "max": MISALIGNMENT_MAX_RAD, "unit": "rad"})
    pitch_rad: float = field(default=0.0, metadata={"min": -MISALIGNMENT_MAX_RAD,
                                                    "max": MISALIGNMENT_MAX_RAD, "unit": "rad"})
    yaw_rad: float = field(default=0.0, metadata={"min": -MISALIGNMENT_MAX_RAD,
                                                  "max": MISALIGNMENT_MAX_RAD, "unit": "rad"})

    def quaternion(self) -> np.ndarray:
        """q_m [..., 4] (the angles may be arrays [N], one rotation per vehicle of a batch)."""
        return rotations.from_euler(*np.broadcast_arrays(self.roll_rad, self.pitch_rad, self.yaw_rad))

    def measured(self, quat: np.ndarray) -> np.ndarray:
        """The attitude [N, 4] that motion capture reports for the true attitude `quat` [N, 4]."""
        return rotations.multiply(quat, self.quaternion())

    def true(self, quat: np.ndarray) -> np.ndarray:
        """The true attitude [N, 4] behind a measured one: q_meas ⊗ q_m⁻¹."""
        return rotations.multiply(quat, rotations.conjugate(self.quaternion()))


MEASUREMENT_EFFECTS = ("mocap_misalignment",)
"""Effects on what is measured, not on the dynamics."""


def bounds(cls: type, name: str) -> tuple[float, float]:
    """The physical range of parameter `name` of effect class `cls` (±inf where it has none)."""
    meta = {f.name: f.metadata for f in dataclasses.fields(cls)}[name]
    return float(meta.get("min", -math.inf)), float(meta.get("max", math.inf))


def torque_authority_nm(arm_m: float, torque_per_thrust_m: float, hover_thrust_n: float,
                        min_thrust_n: float, max_thrust_n: float) -> tuple[float, float, float]:
    """The largest constant roll, pitch and yaw torque the motors can cancel at hover [N m].

    Each motor can move ±ΔT from the hover thrust, ΔT = min(T_max − T_h, T_h − T_min);
    two motors up and two down give l·4ΔT about x or y (SPEC §4: τx = l(−T1 + T2 + T3 − T4))
    and κ·4ΔT about z. A larger bias could not be flown, so it bounds `torque_bias`.
    """
    margin = max(min(max_thrust_n - hover_thrust_n, hover_thrust_n - min_thrust_n), 0.0)
    return 4.0 * arm_m * margin, 4.0 * arm_m * margin, 4.0 * torque_per_thrust_m * margin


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
    "motor_gains": MotorGains,
    "torque_bias": TorqueBias,
    "motor_delay": MotorDelay,
    "mocap_misalignment": MocapMisalignment,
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
    motor_gains: MotorGains | None = None
    torque_bias: TorqueBias | None = None
    motor_delay: MotorDelay | None = None
    mocap_misalignment: MocapMisalignment | None = None

    def names(self) -> list[str]:
        return [f.name for f in dataclasses.fields(self) if getattr(self, f.name) is not None]

    def to_mapping(self) -> dict[str, dict[str, Any]]:
        out = {}
        for name in self.names():
            params = dataclasses.asdict(getattr(self, name))
            out[name] = {k: (list(v) if isinstance(v, tuple) else v)
                         for k, v in params.items() if v is not None}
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
    for f in dataclasses.fields(effect):
        if "min" not in f.metadata:
            continue
        lo, hi = bounds(type(effect), f.name)
        value = getattr(effect, f.name)
        for v in (value if isinstance(value, tuple) else (value,)):
            if not lo <= v <= hi:
                raise ConfigError(source, key + f.name, list(value) if isinstance(value, tuple) else value,
                                  f"must be within [{lo:g}, {hi:g}]{(' ' + f.metadata['unit']).rstrip()} "
                                  "(the physical range of the effect)")


def _default(cls: type, name: str) -> Any:
    return {f.name: f.default for f in dataclasses.fields(cls)}[name]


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
        elif isinstance(_default(cls, key), tuple):
            size = len(_default(cls, key))
            if not isinstance(value, (list, tuple)) or len(value) != size:
                raise ConfigError(source, f"effects.{name}.{key}", value,
                                  f"must be a list of {size} numbers (one per motor, SPEC §2 order)")
            values[key] = tuple(real({key: v}, key, source, f"effects.{name}.") for v in value)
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
