"""Domain randomisation: a vehicle drawn per episode through the effects catalogue (SPEC §5),
and a bank that lets a batch of differently drawn vehicles step in one `sim.dynamics.step`.

Draws are relative to the configured vehicle: mass × U(1 ± mass_rel) (mass is a vehicle
field, not an effect), thrust gain k × U(1 ± thrust_gain_rel) (`thrust_gain`), each
principal inertia × U(1 ± inertia_rel) (`inertia`), and a motor time constant
U(tau_s_min, tau_s_max) (`motor_lag`; absolute, since the nominal vehicle has none), and
each motor's gain × U(lo, hi) and one motor's further × U(lo, hi) (`motor_gains`: unequal
motors, a weak one).

Around fitted values (`spreads`): each `ParameterSpread` draws one effect parameter the
vehicle carries (e.g. `motor_delay.delay_s` found by `quad discrepancy`) uniformly within
its interval, usually the fitted value ± k·σ of its standard error (`spread_around`), kept
within what the effect catalogue allows (`sim.effects`). These draws come first; the
relative ones above act on the drawn vehicle.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from sim.dynamics import Model
from sim.effects import CATALOGUE, bounds, parse_effect
from sim.errors import ConfigError
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class ParameterSpread:
    """One effect parameter drawn per episode from U(low, high)."""

    effect: str
    """An effect of the catalogue (SPEC §5) that the vehicle carries."""
    param: str
    """One of its parameters, e.g. `delay_s`."""
    low: float
    high: float
    index: int | None = None
    """The element of a per-motor parameter (`motor_gains.k`: 0–3); None for a scalar one."""

    def __post_init__(self):
        if self.effect not in CATALOGUE:
            raise ValueError(f"randomisation spread {self.effect!r}: not an effect (known: "
                             f"{', '.join(CATALOGUE)})")
        names = [f.name for f in dataclasses.fields(CATALOGUE[self.effect])]
        if self.param not in names:
            raise ValueError(f"randomisation spread {self.effect}.{self.param}: {self.effect} has "
                             f"{', '.join(names)}")
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ValueError(f"randomisation spread {self.label}: [{self.low!r}, {self.high!r}] must be "
                             "finite with low <= high")
        object.__setattr__(self, "low", float(self.low))
        object.__setattr__(self, "high", float(self.high))

    @property
    def label(self) -> str:
        return f"{self.effect}.{self.param}" + ("" if self.index is None else f"[{self.index}]")


def _valid(effect: str, params: dict) -> bool:
    """Whether `params` make a valid `effect` (the catalogue's own checks, as a vehicle file)."""
    try:
        parse_effect(effect, params, "<spread>")
    except ConfigError:
        return False
    return True


def spread_around(vehicle: Vehicle, effect: str, param: str, sigma: float, k: float,
                  index: int | None = None, min_rel: float = 0.0) -> ParameterSpread:
    """The interval value ± max(k·σ, min_rel·|value|) around the value `vehicle` carries (a
    fit's standard error counts only the noise, not what the model still gets wrong, so
    `min_rel` can widen an interval the data claim to know too well), within the parameter's
    physical range (`sim.effects.bounds`) and its sign rule: a parameter that may not be
    negative stops at 0, and one that must be positive at half its value (a spread that
    wide says the flights hardly measured it)."""
    fitted = getattr(vehicle.effects, effect, None)
    if fitted is None:
        raise ValueError(f"{vehicle.source}: has no effect {effect!r} to spread around (it has "
                         f"{', '.join(vehicle.effects.names()) or 'none'})")
    if not all(math.isfinite(x) and x >= 0 for x in (sigma, k, min_rel)):
        raise ValueError(f"spread of {effect}.{param}: sigma {sigma!r}, k {k!r} and min_rel {min_rel!r} "
                         "must be finite, not negative")
    params = {key: (list(v) if isinstance(v, tuple) else v)
              for key, v in dataclasses.asdict(fitted).items() if v is not None}
    value = params[param] if index is None else params[param][index]
    lo_bound, hi_bound = bounds(CATALOGUE[effect], param)
    half = max(k * sigma, min_rel * abs(value))
    low, high = max(value - half, lo_bound), min(value + half, hi_bound)

    def at(v):
        trial = dict(params)
        if index is None:
            trial[param] = v
        else:
            trial[param] = list(trial[param])
            trial[param][index] = v
        return trial

    if value >= 0 and low < 0 and not _valid(effect, at(-abs(value) - 1.0)):
        low = 0.0 if _valid(effect, at(0.0)) else 0.5 * value
    elif value > 0 and low <= 0 and not _valid(effect, at(0.0)):
        low = 0.5 * value
    return ParameterSpread(effect, param, low, max(low, high), index)


def _draw_spreads(vehicle: Vehicle, spreads: tuple[ParameterSpread, ...],
                  rng: np.random.Generator) -> tuple[Vehicle, dict]:
    """`vehicle` with every spread parameter drawn, and the draws by label."""
    effects, draws = vehicle.effects, {}
    for spread in spreads:
        current = getattr(effects, spread.effect)
        if current is None:
            raise ValueError(f"{vehicle.source}: randomisation spread {spread.label} needs the vehicle to "
                             f"carry {spread.effect}")
        params = {key: (list(v) if isinstance(v, tuple) else v)
                  for key, v in dataclasses.asdict(current).items() if v is not None}
        value = float(rng.uniform(spread.low, spread.high))
        if spread.index is None:
            params[spread.param] = value
        else:
            params[spread.param][spread.index] = value
        effects = effects.with_effect(spread.effect, **params)
        draws[spread.label] = value
    return dataclasses.replace(vehicle, effects=effects), draws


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
    motor_gain_range: tuple[float, float] | None = None
    """Each motor's thrust and torque scaled by its own U(lo, hi) (effect `motor_gains`, on top
    of the vehicle's): unequal motors. None: as the vehicle."""
    weak_motor_range: tuple[float, float] | None = None
    """One motor, drawn at random, further scaled by U(lo, hi) (effect `motor_gains`): a weak
    motor, a chipped propeller. None: none."""
    spreads: tuple[ParameterSpread, ...] = ()
    """Effect parameters drawn within their intervals (`spread_around`), before the rest."""

    def __post_init__(self):
        object.__setattr__(self, "spreads", tuple(
            s if isinstance(s, ParameterSpread) else ParameterSpread(**s) for s in self.spreads))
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
        for name in ("motor_gain_range", "weak_motor_range"):
            value = getattr(self, name)
            if value is None:
                continue
            lo, hi = value
            if not 0.0 < lo <= hi:
                raise ValueError(f"randomisation.{name} = {value!r}: needs 0 < lo <= hi")
            object.__setattr__(self, name, (float(lo), float(hi)))

    @property
    def enabled(self) -> bool:
        return bool(self.mass_rel or self.thrust_gain_rel or self.inertia_rel
                    or self.motor_lag_tau_s is not None or self.motor_gain_range is not None
                    or self.weak_motor_range is not None or self.spreads)

    def longest_delay_s(self, base: Vehicle) -> float:
        """The longest motor delay a draw can give (0 without motor_delay)."""
        delay = base.effects.motor_delay
        longest = 0.0 if delay is None else float(np.max(delay.delay_s))
        return max([longest] + [s.high for s in self.spreads if s.effect == "motor_delay"])


def sample_vehicle(base: Vehicle, rand: Randomisation, rng: np.random.Generator) -> tuple[Vehicle, dict]:
    """A vehicle drawn from `rand` around `base`, and the draws (parameter → value) for the record."""
    vehicle, draws = _draw_spreads(base, rand.spreads, rng)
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
    if rand.motor_gain_range is not None or rand.weak_motor_range is not None:
        k = np.ones(4) if effects.motor_gains is None else np.array(effects.motor_gains.k, dtype=float)
        if rand.motor_gain_range is not None:
            k *= rng.uniform(*rand.motor_gain_range, size=4)
        if rand.weak_motor_range is not None:
            k[rng.integers(4)] *= rng.uniform(*rand.weak_motor_range)
        effects = effects.with_effect("motor_gains", k=tuple(float(v) for v in k))
        draws.update({f"motor_gains.k[{i}]": float(v) for i, v in enumerate(k)})
    return dataclasses.replace(vehicle, effects=effects), draws


_ROWS = ("inertia", "rotor_scale", "roll_per_thrust", "pitch_per_thrust", "yaw_per_thrust", "gyro")
"""The Model fields that differ between drawn vehicles (tuples of floats); `bias_acc` too
where the vehicle has a torque bias."""

CHUNK = 4096
"""Largest batch stepped at once (as in sim.dynamics)."""


def effect_scalars(vehicle: Vehicle) -> list[tuple[str, str]]:
    """(effect, parameter) of every real-valued parameter of the effects `vehicle` carries: the
    ones `sim.dynamics` may read while it steps (drag, motor lag and delay, …)."""
    out = []
    for name in vehicle.effects.names():
        effect = getattr(vehicle.effects, name)
        out += [(name, f.name) for f in dataclasses.fields(effect)
                if isinstance(getattr(effect, f.name), float)]
    return out


def compiled(vehicle: Vehicle, period_s: float, delay_slots: int = 0) -> Model:
    """`vehicle`'s Model at the control period, keeping at least `delay_slots` past commands
    (with motor_delay): every vehicle of a fleet must have the same state size, which the
    longest delay a randomisation can draw sets."""
    model = Model.from_vehicle(vehicle, period_s)
    if vehicle.effects.motor_delay is None or model.delay_slots >= delay_slots:
        return model
    extra = delay_slots - model.delay_slots
    return dataclasses.replace(model, dim=model.dim + 4 * extra, delay_slots=delay_slots)


def delay_slots(base: Vehicle, rand: Randomisation, period_s: float) -> int:
    """The past commands a fleet of `base` drawn by `rand` keeps: those of its longest delay."""
    if base.effects.motor_delay is None:
        return 0
    return max(1, math.ceil(rand.longest_delay_s(base) / period_s - 1e-9))


class ModelBank:
    """Models of N vehicles as one, for a batched `step`: each varying constant an array [N].

    `sim.dynamics` does its arithmetic on rows [N], so a Model whose constants are arrays
    [N] instead of floats steps N different vehicles at once: the compiled rows (inertia,
    rotor scales, …), the mass and every real-valued effect parameter (`effect_scalars`).
    The arrays are written in place when a vehicle is redrawn (`set`); `chunks` are the
    Models to step, each over at most CHUNK vehicles and never a single one (the
    simulator's float path wants floats). Every vehicle must have the same structure
    (effects present, actuator, arm, delay slots).
    """

    def __init__(self, models: list[Model]):
        first = models[0]
        self.n = len(models)
        self._names = _ROWS + (("bias_acc",) if first.bias_acc is not None else ())
        self._rows = {name: np.array([getattr(m, name) for m in models], dtype=float).T
                      for name in self._names}
        self._mass = np.array([m.vehicle.mass_kg for m in models], dtype=float)
        self._scalars = {key: np.array([getattr(getattr(m.vehicle.effects, key[0]), key[1]) for m in models],
                                       dtype=float) for key in effect_scalars(first.vehicle)}
        self.chunks: list[tuple[slice, Model]] = []
        count = -(-self.n // CHUNK)
        edges = np.linspace(0, self.n, count + 1).astype(int)
        for a, b in zip(edges[:-1], edges[1:]):
            span = slice(int(a), int(b))
            effects = first.vehicle.effects
            for (name, param), values in self._scalars.items():
                effects = dataclasses.replace(
                    effects, **{name: dataclasses.replace(getattr(effects, name), **{param: values[span]})})
            vehicle = dataclasses.replace(first.vehicle, mass_kg=self._mass[span], effects=effects)
            fields = {name: tuple(row[span] for row in rows) for name, rows in self._rows.items()}
            self.chunks.append((span, dataclasses.replace(first, vehicle=vehicle, **fields)))

    def set(self, i: int, model: Model) -> None:
        """Vehicle i is now `model`."""
        for name, rows in self._rows.items():
            rows[:, i] = getattr(model, name)
        self._mass[i] = model.vehicle.mass_kg
        for (name, param), values in self._scalars.items():
            values[i] = getattr(getattr(model.vehicle.effects, name), param)
