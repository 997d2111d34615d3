"""Synthetic flights with hidden effects: the tests' and the benchmarks' ground truth.

The true vehicle is the nominal one with one SPEC §5 effect switched on, or several; the PID
baseline, designed for the nominal vehicle (it does not know the effect), flies it
closed loop through a flight plan; the log records motion-capture noise and lost
frames, as `sim.flight.fly` makes them. The tool then sees only the log and the
nominal vehicle.

Plans: the four SPEC §7 trajectories, and plans that excite one effect each — fast
translations (drag), repeated take-offs and landings (ground effect), and square_z
compressed to 60 s and 30 s (the speed benchmark, the tests).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from sim.controllers.pid import PIDController
from sim.dynamics import Model
from sim.flight import Flight, MocapNoise, fly, save_flight
from sim.trajectories import START_POSITION, TRAJECTORIES, Trajectory
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class Plan:
    """A flight plan: waypoints and where the flight starts (level, at rest)."""

    trajectory: Trajectory
    start: tuple[float, float, float] = START_POSITION

    @property
    def name(self) -> str:
        return self.trajectory.name


def _plan(name, waypoints, segment_s, **kw) -> Plan:
    return Plan(Trajectory(name, tuple(waypoints), segment_s), **kw)


PLANS: dict[str, Plan] = {
    **{name: Plan(traj) for name, traj in TRAJECTORIES.items()},
    "square_z_60s": _plan("square_z_60s", TRAJECTORIES["square_z"].waypoints, 12.0),
    "square_z_30s": _plan("square_z_30s", TRAJECTORIES["square_z"].waypoints, 6.0),
    "dash": _plan("dash", [(0, 0, -1.2), (1.5, 0, -1.2), (-1.5, 0, -1.2), (0, 1.5, -1.0), (0, -1.5, -1.4),
                           (1.2, 1.2, -1.2), (-1.2, -1.2, -1.2), (0, 0, -1.2)], 6.0),
    "hops": _plan("hops", [(0, 0, -0.6), (0, 0, 0.0), (0.3, 0, -0.4), (0.3, 0, 0.0), (0, 0.3, -0.8),
                           (0, 0.3, 0.0)], 7.0, start=(0.0, 0.0, 0.0)),
}
"""Flight plans by name."""


PERIOD_S = 0.02
"""Control period of the synthetic flights (SPEC §3: 50 Hz)."""

MOCAP = MocapNoise()
"""Motion-capture noise of the issue: σ 0.5 mm, 0.2°."""


def hidden(nominal: Vehicle, effect: str | dict | None, **params) -> Vehicle:
    """The true vehicle: nominal with one effect (validated as a vehicle file would be), or with
    several: `effect` a mapping {name: parameters}."""
    if isinstance(effect, dict):
        for name, values in effect.items():
            nominal = hidden(nominal, name, **values)
        return nominal
    if effect is None or effect == "none":
        return nominal
    return dataclasses.replace(nominal, effects=nominal.effects.with_effect(effect, **params))


def synthetic_flight(truth: Vehicle, nominal: Vehicle, plan: Plan | str, *, seed: int = 0,
                     noise: MocapNoise | None = MOCAP, drop_frames: float = 0.05) -> Flight:
    """`truth` flown by the PID baseline designed for `nominal` through `plan`."""
    plan = PLANS[plan] if isinstance(plan, str) else plan
    return fly(Model.from_vehicle(truth, period_s=PERIOD_S), PIDController(nominal), plan.trajectory,
               period_s=PERIOD_S, seed=seed, mocap_noise=noise,
               drop_frames=drop_frames, start=plan.start)


def write_synthetic_log(path: str | Path, truth: Vehicle, nominal: Vehicle, plan: Plan | str, *,
                        seed: int = 0, noise: MocapNoise | None = MOCAP,
                        drop_frames: float = 0.05) -> Path:
    """A synthetic flight written as a SPEC §10 log; the sidecar records the truth."""
    plan = PLANS[plan] if isinstance(plan, str) else plan
    flight = synthetic_flight(truth, nominal, plan, seed=seed, noise=noise, drop_frames=drop_frames)
    if not flight.completed:
        raise RuntimeError(f"the synthetic flight of plan {plan.name} left the limits "
                           f"at t = {flight.t[-1]:.2f} s")
    nominal_model = Model.from_vehicle(nominal)
    save_flight(flight, path, nominal_model, "pid",
                extra={"hidden_effects": truth.effects.to_mapping(), "plan": plan.name})
    return Path(path)
