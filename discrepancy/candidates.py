"""Each effect of SPEC §5 as a parametrised extension of the nominal vehicle.

A `Candidate` names the effect, its free parameters (start value, bounds, the scale of a
typical change) and any fixed choice (which motor is weak, whether drag is linear or
quadratic). `effects(base, theta)` writes the parameters into the vehicle's effects;
theta may hold arrays [N], one value per vehicle of a batch, so that many parameter
values fly at once through `sim.dynamics.step` (see `training.randomisation.ModelBank`).
Parameters that a candidate does not free stay at "no effect".
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.effects import (
    CATALOGUE,
    MISALIGNMENT_MAX_RAD,
    MOTOR_DELAY_MAX_S,
    MOTOR_GAIN_RANGE,
    Effects,
    torque_authority_nm,
)
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class Param:
    """One free parameter of a candidate."""

    name: str
    start: float
    lower: float
    upper: float
    scale: float
    """Size of a typical change: steps and finite differences are measured in it."""


@dataclass(frozen=True)
class Candidate:
    """One effect with some of its parameters free."""

    effect: str
    """The SPEC §5 name."""
    params: tuple[Param, ...]
    fixed: dict[str, Any] = field(default_factory=dict)
    """Parameters held at a value (e.g. `motor: 2`)."""
    variant: str = ""
    """Which form of the effect, where it has several (e.g. `linear` drag, motor `3`)."""
    grid: tuple[tuple[float, ...], ...] = ()
    """Start values to try for a nonlinear parameter (one tuple per grid point)."""
    packed: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Scalar parameters that form one vector parameter of the effect (`k` = (k1, k2, k3, k4))."""

    @property
    def label(self) -> str:
        return self.effect if not self.variant else f"{self.effect}[{self.variant}]"

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def start(self) -> np.ndarray:
        return np.array([p.start for p in self.params])

    def lower(self) -> np.ndarray:
        return np.array([p.lower for p in self.params])

    def upper(self) -> np.ndarray:
        return np.array([p.upper for p in self.params])

    def scale(self) -> np.ndarray:
        return np.array([p.scale for p in self.params])

    def values(self, theta) -> dict[str, Any]:
        """The effect's parameters: the fixed ones, then theta by name, vectors packed."""
        values = dict(self.fixed) | {p.name: v for p, v in zip(self.params, theta)}
        for name, parts in self.packed.items():
            values[name] = tuple(values.pop(n) for n in parts)
        return values

    def neutral(self, name: str) -> float | None:
        """The "no effect" value of parameter `name` (None where the effect has none, e.g. inertia)."""
        defaults = dataclasses.asdict(CATALOGUE[self.effect]())
        for vector, parts in self.packed.items():
            if name in parts:
                return defaults[vector][parts.index(name)]
        return defaults.get(name)

    def effects(self, base: Effects, theta) -> Effects:
        """base with this effect set to theta (no validation: theta may be arrays)."""
        return dataclasses.replace(base, **{self.effect: CATALOGUE[self.effect](**self.values(theta))})

    def vehicle(self, vehicle: Vehicle, theta) -> Vehicle:
        return dataclasses.replace(vehicle, effects=self.effects(vehicle.effects, theta))

    def validated(self, vehicle: Vehicle, theta) -> Vehicle:
        """The vehicle with the effect at theta, checked as a vehicle file would be."""
        values = {k: _plain(k, v) for k, v in self.values(theta).items()}
        return dataclasses.replace(vehicle, effects=vehicle.effects.with_effect(self.effect, **values))

    def report_params(self, theta) -> dict[str, Any]:
        """All of the effect's parameters as they would be written (no effect where not free)."""
        full = dataclasses.asdict(CATALOGUE[self.effect]()) | self.values(theta)
        return {k: _plain(k, v) for k, v in full.items() if v is not None}


@dataclass(frozen=True)
class Combination:
    """Several candidates fitted as one: theta is their parameters one after another.

    It has a Candidate's interface (parameters, bounds, scales, `effects`, `vehicle`,
    `validated`), so the equation and output-error fits take it as they take one effect;
    `split` gives each part its own slice of theta. `first` holds start values for every
    part but the last (the causes already found, at their fitted values); the last part
    is started on its own grid.
    """

    parts: tuple[Candidate, ...]
    first: tuple[float, ...] = ()

    @property
    def effect(self) -> str:
        return "+".join(p.effect for p in self.parts)

    @property
    def label(self) -> str:
        return "+".join(p.label for p in self.parts)

    @property
    def params(self) -> tuple[Param, ...]:
        return tuple(q for p in self.parts for q in p.params)

    @property
    def names(self) -> list[str]:
        return [q.name for q in self.params]

    @property
    def grid(self) -> tuple[tuple[float, ...], ...]:
        last = self.parts[-1]
        head = self.first or tuple(float(v) for p in self.parts[:-1] for v in p.start())
        tails = last.grid or (tuple(float(v) for v in last.start()),)
        return tuple(head + tuple(t) for t in tails)

    def start(self) -> np.ndarray:
        return np.concatenate([p.start() for p in self.parts])

    def lower(self) -> np.ndarray:
        return np.concatenate([p.lower() for p in self.parts])

    def upper(self) -> np.ndarray:
        return np.concatenate([p.upper() for p in self.parts])

    def scale(self) -> np.ndarray:
        return np.concatenate([p.scale() for p in self.parts])

    def slices(self) -> list[slice]:
        out, at = [], 0
        for p in self.parts:
            out.append(slice(at, at + len(p.params)))
            at += len(p.params)
        return out

    def split(self, theta) -> list:
        """Each part's share of theta: a list of per-parameter values (rows), or an array [..., P]."""
        if isinstance(theta, list):
            return [theta[s] for s in self.slices()]
        theta = np.asarray(theta, dtype=float)
        return [theta[..., s] for s in self.slices()]

    def effects(self, base: Effects, theta) -> Effects:
        for part, values in zip(self.parts, self.split(theta)):
            base = part.effects(base, values)
        return base

    def vehicle(self, vehicle: Vehicle, theta) -> Vehicle:
        return dataclasses.replace(vehicle, effects=self.effects(vehicle.effects, theta))

    def validated(self, vehicle: Vehicle, theta) -> Vehicle:
        for part, values in zip(self.parts, self.split(theta)):
            vehicle = part.validated(vehicle, values)
        return vehicle


def parts_of(candidate) -> tuple[Candidate, ...]:
    """The single candidates a candidate or a Combination is made of."""
    return candidate.parts if isinstance(candidate, Combination) else (candidate,)


def combine(candidates, first=()) -> Candidate | Combination:
    """One candidate as itself, several as a Combination (nested ones flattened)."""
    parts = tuple(p for c in candidates for p in parts_of(c))
    return parts[0] if len(parts) == 1 else Combination(parts, tuple(float(v) for v in first))


def _plain(key: str, value):
    """A parameter as plain Python: the motor number an int, a vector a list of floats."""
    if key == "motor":
        return int(value)
    if isinstance(value, (tuple, list)):
        return [float(v) for v in value]
    return float(value)


def candidates(vehicle: Vehicle, has_vbat: bool) -> list[Candidate]:
    """Every effect of the vocabulary, in each form worth trying, for this vehicle.

    Bounds are generous physical limits for the vehicle's size; scales are the size of
    a realistic effect (1 cm, a few percent of the weight, 10 % of an inertia).
    """
    mass, arm, weight = vehicle.mass_kg, vehicle.arm_m, vehicle.mass_kg * vehicle.gravity_mps2
    ixx, iyy, izz = vehicle.inertia_kgm2
    if vehicle.effects.inertia is not None:
        fx = vehicle.effects.inertia
        ixx, iyy, izz = (n if t is None else t for n, t in zip((ixx, iyy, izz), (fx.ixx, fx.iyy, fx.izz)))
    d_hi, d_scale = 5.0 * mass, 0.2 * mass
    lin = (Param("d_xy", 0.0, 0.0, d_hi, d_scale), Param("d_z", 0.0, 0.0, d_hi, d_scale))
    quad = (Param("c_xy", 0.0, 0.0, d_hi, d_scale), Param("c_z", 0.0, 0.0, d_hi, d_scale))
    out = [
        Candidate("drag", lin, variant="linear"),
        Candidate("drag", quad, variant="quadratic"),
        Candidate("drag", lin + quad, variant="linear+quadratic"),
        Candidate("motor_lag", (Param("tau_s", 0.05, 0.01, 0.5, 0.01),),
                  grid=tuple((t,) for t in (0.01, 0.02, 0.04, 0.07, 0.12, 0.2))),
        Candidate("ground_effect", (Param("rotor_radius_m", 2 * arm, 0.1 * arm, 6.0 * arm, 0.1 * arm),),
                  grid=tuple((f * arm,) for f in (0.3, 0.6, 1.0, 1.5, 2.5))),
        Candidate("thrust_gain", (Param("k", 1.0, 0.3, 3.0, 0.02),)),
    ]
    out += [Candidate("motor_imbalance", (Param("k", 1.0, 0.2, 3.0, 0.02),), fixed={"motor": m},
                      variant=str(m)) for m in (1, 2, 3, 4)]
    out += [
        Candidate("com_offset", (Param("dx_m", 0.0, -0.5 * arm, 0.5 * arm, 0.005),
                                 Param("dy_m", 0.0, -0.5 * arm, 0.5 * arm, 0.005))),
        Candidate("inertia", (Param("ixx", ixx, 0.2 * ixx, 5 * ixx, 0.05 * ixx),
                              Param("iyy", iyy, 0.2 * iyy, 5 * iyy, 0.05 * iyy),
                              Param("izz", izz, 0.2 * izz, 5 * izz, 0.05 * izz))),
        Candidate("external_force", tuple(Param(n, 0.0, -weight, weight, 0.02 * weight)
                                          for n in ("fx_n", "fy_n", "fz_n"))),
    ]
    if has_vbat:
        out.append(Candidate("battery_sag", (Param("v_ref", 0.0, 0.0, 0.0, 0.0),), variant="vbat"))
    else:
        out.append(Candidate("battery_sag", (Param("s_per_s", 0.0, 0.0, 0.05, 2e-4),), variant="time"))
    return out + new_candidates(vehicle)


def new_candidates(vehicle: Vehicle) -> list[Candidate]:
    """motor_gains, torque_bias, motor_delay and mocap_misalignment, searched within their
    physical ranges (`sim.effects`): gains 0.5–1.5, delay 0–0.1 s, misalignment ±10°, and a
    torque bias no larger than the motors can cancel at hover (`torque_authority_nm`)."""
    act = vehicle.actuator
    lo, hi = MOTOR_GAIN_RANGE
    gains = tuple(Param(f"k{i}", 1.0, lo, hi, 0.02) for i in (1, 2, 3, 4))
    authority = torque_authority_nm(
        vehicle.arm_m, act.torque_per_thrust(), vehicle.mass_kg * vehicle.gravity_mps2 / 4,
        float(act.thrust(np.array(act.min))), float(act.thrust(np.array(act.max))))
    bias = tuple(Param(n, 0.0, -a, a, 0.02 * a) for n, a in zip(("tx_nm", "ty_nm", "tz_nm"), authority))
    turn = tuple(Param(n, 0.0, -MISALIGNMENT_MAX_RAD, MISALIGNMENT_MAX_RAD, 0.002)
                 for n in ("roll_rad", "pitch_rad", "yaw_rad"))
    return [
        Candidate("motor_gains", gains, packed={"k": tuple(p.name for p in gains)}),
        Candidate("torque_bias", bias),
        Candidate("motor_delay", (Param("delay_s", 0.02, 0.0, MOTOR_DELAY_MAX_S, 0.002),),
                  grid=tuple((d,) for d in (0.005, 0.01, 0.02, 0.04, 0.07))),
        Candidate("mocap_misalignment", turn),
    ]


def bound_limited(candidate: Candidate, theta, tolerance: float = 1e-3) -> list[str]:
    """Names of the parameters that ended at a search bound: not findings but proxies.

    A parameter counts when it lies within `tolerance` of its search range from a bound;
    a bound that is the parameter's start or its "no effect" value (drag ≥ 0, delay ≥ 0)
    does not count: resting there says the effect is absent, not that physics stopped the fit.
    """
    names = []
    for p, value in zip(candidate.params, np.asarray(theta, dtype=float)):
        near = tolerance * (p.upper - p.lower)
        neutral = (p.start, candidate.neutral(p.name))
        hit = [b for b in (p.lower, p.upper) if abs(value - b) <= near and b not in neutral]
        if hit:
            names.append(p.name)
    return names


def flat_params(params: dict) -> dict[str, float]:
    """Reported parameters as scalars for comparing fits: a vector (motor_gains' k) as one
    entry per motor (k1…k4) holding its deviation from 1, the others as they are."""
    out = {}
    for key, value in params.items():
        if isinstance(value, (list, tuple)):
            out.update({f"{key}{i + 1}": v - 1.0 for i, v in enumerate(value)})
        else:
            out[key] = value
    return out


def with_vbat_range(candidate: Candidate, vbat: np.ndarray) -> Candidate:
    """The v_ref battery candidate given the logged voltages: starts at their mean."""
    lo, hi, mid = float(np.min(vbat)), float(np.max(vbat)), float(np.mean(vbat))
    return dataclasses.replace(candidate, params=(Param("v_ref", mid, 0.5 * lo, 2.0 * hi, 0.01 * mid),))


__all__ = ["Candidate", "Combination", "Param", "bound_limited", "candidates", "combine", "flat_params",
           "new_candidates", "parts_of", "with_vbat_range"]
