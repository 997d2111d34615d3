"""Domain randomisation: a vehicle drawn per episode through the effects catalogue (SPEC §5),
and a bank that lets a batch of differently drawn vehicles step in one `sim.dynamics.step`.

Draws are relative to the configured vehicle: mass × U(1 ± mass_rel) (mass is a vehicle
field, not an effect), thrust gain k × U(1 ± thrust_gain_rel) (`thrust_gain`), each
principal inertia × U(1 ± inertia_rel) (`inertia`), and a motor time constant
U(tau_s_min, tau_s_max) (`motor_lag`; absolute, since the nominal vehicle has none).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from sim.dynamics import Model
from sim.effects import MotorLag
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class Randomisation:
    """Per-episode parameter ranges; all off by default."""

    mass_rel: float = 0.0
    """Mass scaled by U(1 − r, 1 + r)."""
    thrust_gain_rel: float = 0.0
    """All rotor thrusts and torques scaled by U(1 − r, 1 + r) (effect `thrust_gain`)."""
    inertia_rel: float = 0.0
    """Ixx, Iyy, Izz each scaled by its own U(1 − r, 1 + r) (effect `inertia`)."""
    motor_lag_tau_s: tuple[float, float] | None = None
    """Motor time constant drawn from U(lo, hi) [s] (effect `motor_lag`); None: as the vehicle."""

    def __post_init__(self):
        for name in ("mass_rel", "thrust_gain_rel", "inertia_rel"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"randomisation.{name} = {value!r}: must be in [0, 1)")
        if self.motor_lag_tau_s is not None:
            lo, hi = self.motor_lag_tau_s
            if not 0.0 < lo <= hi:
                raise ValueError(f"randomisation.motor_lag_tau_s = {self.motor_lag_tau_s!r}: "
                                 "needs 0 < lo <= hi")
            object.__setattr__(self, "motor_lag_tau_s", (float(lo), float(hi)))

    @property
    def enabled(self) -> bool:
        return bool(self.mass_rel or self.thrust_gain_rel or self.inertia_rel
                    or self.motor_lag_tau_s is not None)


def sample_vehicle(base: Vehicle, rand: Randomisation, rng: np.random.Generator) -> tuple[Vehicle, dict]:
    """A vehicle drawn from `rand` around `base`, and the draws (parameter → value) for the record."""
    vehicle, draws = base, {}
    if rand.mass_rel:
        mass = base.mass_kg * rng.uniform(1.0 - rand.mass_rel, 1.0 + rand.mass_rel)
        vehicle = dataclasses.replace(vehicle, mass_kg=float(mass))
        draws["mass_kg"] = float(mass)
    effects = vehicle.effects
    if rand.thrust_gain_rel:
        k0 = 1.0 if effects.thrust_gain is None else effects.thrust_gain.k
        k = k0 * rng.uniform(1.0 - rand.thrust_gain_rel, 1.0 + rand.thrust_gain_rel)
        effects = effects.with_effect("thrust_gain", k=float(k))
        draws["thrust_gain.k"] = float(k)
    if rand.inertia_rel:
        nominal = Model.from_vehicle(base).inertia
        scale = rng.uniform(1.0 - rand.inertia_rel, 1.0 + rand.inertia_rel, size=3)
        axes = dict(zip(("ixx", "iyy", "izz"), (float(i * s) for i, s in zip(nominal, scale))))
        effects = effects.with_effect("inertia", **axes)
        draws.update({f"inertia.{k}": v for k, v in axes.items()})
    if rand.motor_lag_tau_s is not None:
        tau = float(rng.uniform(*rand.motor_lag_tau_s))
        effects = effects.with_effect("motor_lag", tau_s=tau)
        draws["motor_lag.tau_s"] = tau
    return dataclasses.replace(vehicle, effects=effects), draws


_ROWS = ("inertia", "rotor_scale", "roll_per_thrust", "pitch_per_thrust", "yaw_per_thrust", "gyro")
"""The Model fields that differ between drawn vehicles (tuples of floats)."""

CHUNK = 4096
"""Largest batch stepped at once (as in sim.dynamics)."""


class ModelBank:
    """Models of N vehicles as one, for a batched `step`: each varying constant an array [N].

    `sim.dynamics` does its arithmetic on rows [N], so a Model whose constants are arrays
    [N] instead of floats steps N different vehicles at once. The arrays are written in
    place when a vehicle is redrawn (`set`); `chunks` are the Models to step, each over at
    most CHUNK vehicles and never a single one (the simulator's float path wants floats).
    Every vehicle must have the same structure (effects present, actuator, arm).
    """

    def __init__(self, models: list[Model]):
        first = models[0]
        self.n = len(models)
        self._rows = {name: np.array([getattr(m, name) for m in models], dtype=float).T for name in _ROWS}
        self._mass = np.array([m.vehicle.mass_kg for m in models], dtype=float)
        lag = first.vehicle.effects.motor_lag
        self._tau = None if lag is None else np.array(
            [m.vehicle.effects.motor_lag.tau_s for m in models], dtype=float)
        self.chunks: list[tuple[slice, Model]] = []
        count = -(-self.n // CHUNK)
        bounds = np.linspace(0, self.n, count + 1).astype(int)
        for a, b in zip(bounds[:-1], bounds[1:]):
            span = slice(int(a), int(b))
            effects = first.vehicle.effects
            if self._tau is not None:
                effects = dataclasses.replace(effects, motor_lag=MotorLag(tau_s=self._tau[span]))
            vehicle = dataclasses.replace(first.vehicle, mass_kg=self._mass[span], effects=effects)
            fields = {name: tuple(row[span] for row in rows) for name, rows in self._rows.items()}
            self.chunks.append((span, dataclasses.replace(first, vehicle=vehicle, **fields)))

    def set(self, i: int, model: Model) -> None:
        """Vehicle i is now `model`."""
        for name, rows in self._rows.items():
            rows[:, i] = getattr(model, name)
        self._mass[i] = model.vehicle.mass_kg
        if self._tau is not None:
            self._tau[i] = model.vehicle.effects.motor_lag.tau_s
