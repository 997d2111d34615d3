"""Closed-loop flights of a controller along an evaluation trajectory, and their logs.

The flight starts level and at rest at SPEC §7's start point; each tick the controller
sees the measured pose (true pose plus optional motion-capture noise, in the body frame
that motion capture knows: turned by the vehicle's `mocap_misalignment`, if any) and the
true velocities and rates, as an ideal state estimator would give them.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np

from sim import rotations
from sim.dynamics import Model, full_state, step
from sim.flightlog import write_log
from sim.state import POS, QUAT, RATE, VEL, initial_state
from sim.trajectories import START_POSITION, Trajectory, steady_state_errors

ATTITUDE_LIMIT_RAD = np.pi / 2
GEOFENCE_XY_M = 3.0
CEILING_M = 3.0


class Controller(Protocol):
    def reset(self) -> None: ...

    def update(self, state: np.ndarray, target: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class MocapNoise:
    """White noise on the measured pose, like a motion-capture system's."""

    position_sigma_m: float = 0.0005
    attitude_sigma_rad: float = np.deg2rad(0.2)

    def apply(self, rng: np.random.Generator, position: np.ndarray, quat: np.ndarray):
        noisy_pos = position + rng.normal(0.0, self.position_sigma_m, position.shape)
        small = rng.normal(0.0, self.attitude_sigma_rad, position.shape) / 2
        turn = np.concatenate([np.ones((len(quat), 1)), small], axis=1)
        return noisy_pos, rotations.normalize(rotations.multiply(quat, turn))


@dataclass
class Flight:
    """What a closed-loop flight produced, one row per control tick."""

    trajectory: Trajectory
    period_s: float
    t: np.ndarray
    state: np.ndarray
    """True state at each tick [K, dim]."""
    measured_position: np.ndarray
    measured_quat: np.ndarray
    command: np.ndarray
    target: np.ndarray
    completed: bool
    """False when an attitude or geofence limit ended the flight early (SPEC §7)."""
    wall_s: float = 0.0
    logged: np.ndarray | None = None
    """Ticks whose motion-capture frame arrived, i.e. rows of the log; None: all."""
    info: dict = field(default_factory=dict)

    def steady_state_errors(self) -> np.ndarray:
        return steady_state_errors(self.t, self.state[:, POS], self.trajectory)


def broken_limit(state: np.ndarray) -> str | None:
    """Which SPEC §6 limit the state [N, ≥13] breaks: "attitude" (an Euler angle beyond π/2),
    "box" (|x| or |y| beyond 3 m, altitude above 3 m), or None."""
    if (np.abs(rotations.to_euler(state[:, QUAT])) > ATTITUDE_LIMIT_RAD).any():
        return "attitude"
    if (np.abs(state[:, :2]) > GEOFENCE_XY_M).any() or (state[:, 2] < -CEILING_M).any():
        return "box"
    return None


def out_of_limits(state: np.ndarray) -> bool:
    """SPEC §6 limits: attitude beyond π/2, |x| or |y| beyond 3 m, altitude above 3 m."""
    return broken_limit(state) is not None


def measured_pose(model: Model, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position [N, 3] and attitude [N, 4] as noise-free motion capture reports them."""
    misaligned = model.vehicle.effects.mocap_misalignment
    quat = state[:, QUAT] if misaligned is None else misaligned.measured(state[:, QUAT])
    return state[:, POS], quat


def fly(model: Model, controller: Controller, trajectory: Trajectory, *, period_s: float = 0.02,
        substeps: int = 1, seed: int = 0, mocap_noise: MocapNoise | None = None,
        drop_frames: float = 0.0, start=START_POSITION) -> Flight:
    """Fly one vehicle along `trajectory` from `start` (level, at rest), a tick per `period_s`.

    drop_frames: the fraction of motion-capture frames lost at random. The controller runs
    when a pose arrives, so over a lost frame it computes nothing and the previous command
    stays on the motors; the lost tick has no row in the log (`Flight.logged`).
    """
    if not 0.0 <= drop_frames < 1.0:
        raise ValueError(f"the fraction of dropped frames must be in [0, 1), got {drop_frames}")
    if not (math.isfinite(period_s) and 0.0 < period_s <= trajectory.duration_s):
        raise ValueError(f"period_s = {period_s!r}: must be positive and at most the "
                         f"{trajectory.duration_s:g} s of trajectory {trajectory.name!r}")
    if model.vehicle.effects.motor_delay is not None and model.period_s != period_s:
        raise ValueError(f"the vehicle has a motor_delay: build its model for this flight's period, "
                         f"Model.from_vehicle(vehicle, period_s={period_s!r}) (it has {model.period_s!r})")
    rng = np.random.default_rng(seed)
    ticks = int(round(trajectory.duration_s / period_s))
    hover = model.vehicle.hover_command()
    x = full_state(model, initial_state(1, position=start))
    controller.reset()
    t = np.arange(ticks) * period_s
    states = np.zeros((ticks, model.dim))
    meas_pos, meas_quat = np.zeros((ticks, 3)), np.zeros((ticks, 4))
    commands, targets = np.zeros((ticks, 4)), np.zeros((ticks, 3))
    logged = rng.random(ticks) >= drop_frames
    logged[0] = True
    completed, k = True, 0
    clock = time.perf_counter()
    for k in range(ticks):
        target = trajectory.target(t[k])
        pos, quat = measured_pose(model, x)
        if mocap_noise is not None:
            pos, quat = mocap_noise.apply(rng, pos, quat)
        if logged[k]:
            measured = x.copy()
            measured[:, POS], measured[:, QUAT] = pos, quat
            cmd = controller.update(measured, target[None, :])
        states[k], meas_pos[k], meas_quat[k], commands[k], targets[k] = x[0], pos[0], quat[0], cmd[0], target
        if out_of_limits(x):
            completed = False
            break
        x = step(model, x, cmd, period_s, t=t[k], substeps=substeps)
    n = k + 1
    return Flight(trajectory, period_s, t[:n], states[:n], meas_pos[:n], meas_quat[:n],
                  commands[:n], targets[:n], completed, time.perf_counter() - clock, logged[:n],
                  {"hover_command": hover, "seed": seed, "dropped_frame_fraction": drop_frames,
                   "mocap_noise": None if mocap_noise is None else asdict(mocap_noise)})


def flight_columns(flight: Flight) -> dict[str, np.ndarray]:
    """The SPEC §10 columns of a flight, then the true state and the target."""
    blocks = (
        (("x", "y", "z"), flight.measured_position),
        (("qw", "qx", "qy", "qz"), flight.measured_quat),
        (("m1", "m2", "m3", "m4"), flight.command),
        (("true_x", "true_y", "true_z"), flight.state[:, POS]),
        (("true_qw", "true_qx", "true_qy", "true_qz"), flight.state[:, QUAT]),
        (("u", "v", "w"), flight.state[:, VEL]),
        (("p", "q", "r"), flight.state[:, RATE]),
        (("target_x", "target_y", "target_z"), flight.target),
    )
    cols = {"t": flight.t}
    for names, values in blocks:
        cols.update({name: values[:, i] for i, name in enumerate(names)})
    if flight.logged is not None:
        cols = {name: values[flight.logged] for name, values in cols.items()}
    return cols


def save_flight(flight: Flight, path, model: Model, controller: str, extra: dict | None = None):
    """Write the flight as a SPEC §10 log (the ticks whose frame arrived) with its sidecar."""
    vehicle = model.vehicle
    sidecar = {
        "kind": "simulated",
        "start_time_unix": time.time(),
        "vehicle": vehicle.to_mapping(),
        "vehicle_file": vehicle.source,
        "vehicle_sha256": vehicle.sha256(),
        "controller": controller,
        "trajectory": flight.trajectory.name,
        "control_period_s": flight.period_s,
        "completed": flight.completed,
        "steady_state_error_m": [None if np.isnan(e) else float(e) for e in flight.steady_state_errors()],
        **flight.info,
        **(extra or {}),
    }
    return write_log(path, flight_columns(flight), sidecar)
