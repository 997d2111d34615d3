"""Synthetic flights with one hidden effect: the tests' and the benchmarks' ground truth.

The true vehicle is the nominal one with one SPEC §5 effect switched on; the PID
baseline, designed for the nominal vehicle (it does not know the effect), flies it
closed loop through a flight plan; the log records motion-capture noise and lost
frames, as `sim.flight.fly` makes them. The tool then sees only the log and the
nominal vehicle.

Plans: the four SPEC §7 trajectories, and plans that excite one effect each — fast
translations (drag), repeated take-offs and landings (ground effect), yaw turns
(inertia about z), and a 60 s square_z for the speed benchmark.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.controllers.pid import PIDController
from sim.dynamics import Model
from sim.flight import Flight, MocapNoise, fly, save_flight
from sim.trajectories import START_POSITION, TRAJECTORIES, Trajectory
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class Plan:
    """A flight plan: waypoints, where the flight starts, and an optional yaw per waypoint."""

    trajectory: Trajectory
    start: tuple[float, float, float] = START_POSITION
    yaw_rad: tuple[float, ...] | None = None
    """Heading to hold at each waypoint (None: 0 throughout)."""

    @property
    def name(self) -> str:
        return self.trajectory.name


def _plan(name, waypoints, segment_s, **kw) -> Plan:
    return Plan(Trajectory(name, tuple(waypoints), segment_s), **kw)


PLANS: dict[str, Plan] = {
    **{name: Plan(traj) for name, traj in TRAJECTORIES.items()},
    "square_z_60s": _plan("square_z_60s", TRAJECTORIES["square_z"].waypoints, 12.0),
    "dash": _plan("dash", [(0, 0, -1.2), (1.5, 0, -1.2), (-1.5, 0, -1.2), (0, 1.5, -1.0), (0, -1.5, -1.4),
                           (1.2, 1.2, -1.2), (-1.2, -1.2, -1.2), (0, 0, -1.2)], 6.0),
    "hops": _plan("hops", [(0, 0, -0.6), (0, 0, 0.0), (0.3, 0, -0.4), (0.3, 0, 0.0), (0, 0.3, -0.8),
                           (0, 0.3, 0.0)], 7.0, start=(0.0, 0.0, 0.0)),
    "yaw_turns": _plan("yaw_turns", [(0, 0, -1.0), (0.5, 0, -1.0), (0.5, 0.5, -1.2), (0, 0.5, -1.0),
                                     (0, 0, -1.0), (0, 0, -1.2)], 8.0,
                       yaw_rad=(0.0, 0.8, -0.6, 1.0, -0.8, 0.0)),
}
"""Flight plans by name."""


def hidden(nominal: Vehicle, effect: str | None, **params) -> Vehicle:
    """The true vehicle: nominal with one effect (validated as a vehicle file would be)."""
    if effect is None or effect == "none":
        return nominal
    return dataclasses.replace(nominal, effects=nominal.effects.with_effect(effect, **params))


def synthetic_flight(truth: Vehicle, nominal: Vehicle, plan: Plan | str, *, seed: int = 0,
                     noise: MocapNoise | None = MocapNoise(), drop_frames: float = 0.05) -> Flight:
    """`truth` flown by the PID baseline designed for `nominal` through `plan`."""
    plan = PLANS[plan] if isinstance(plan, str) else plan
    controller = PIDController(nominal) if plan.yaw_rad is None else YawingPID(nominal, plan)
    return fly(Model.from_vehicle(truth), controller, plan.trajectory, seed=seed, mocap_noise=noise,
               drop_frames=drop_frames, start=plan.start)


class YawingPID:
    """The PID baseline holding the plan's heading for the waypoint it is flying to.

    The waypoint count advances when the target changes (consecutive waypoints differ).
    """

    def __init__(self, vehicle: Vehicle, plan: Plan):
        self.pid = PIDController(vehicle)
        self.plan = plan
        self.last_target: np.ndarray | None = None
        self.segment = 0

    def reset(self) -> None:
        self.pid.reset()
        self.segment, self.last_target = 0, None

    def update(self, state: np.ndarray, target: np.ndarray) -> np.ndarray:
        points = np.asarray(self.plan.trajectory.waypoints)
        if self.last_target is not None and not np.array_equal(target[0], self.last_target):
            self.segment += 1
        self.last_target = target[0].copy()
        index = min(self.segment, len(points) - 1)
        return self.pid.update(state, target, yaw_target=float(self.plan.yaw_rad[index]))


def write_synthetic_log(path: str | Path, truth: Vehicle, nominal: Vehicle, plan: Plan | str, *,
                        seed: int = 0, noise: MocapNoise | None = MocapNoise(),
                        drop_frames: float = 0.05) -> Path:
    """A synthetic flight written as a SPEC §10 log; the sidecar records the truth."""
    plan = PLANS[plan] if isinstance(plan, str) else plan
    flight = synthetic_flight(truth, nominal, plan, seed=seed, noise=noise, drop_frames=drop_frames)
    if not flight.completed:
        raise RuntimeError(f"the synthetic flight of plan {plan.name} left the limits at t = {flight.t[-1]:.2f} s")
    nominal_model = Model.from_vehicle(nominal)
    save_flight(flight, path, nominal_model, "pid",
                extra={"hidden_effects": truth.effects.to_mapping(), "plan": plan.name})
    return Path(path)
