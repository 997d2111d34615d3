"""The evaluation protocol of SPEC §7, deterministic (no exploration noise), numpy + onnxruntime.

Hover: `episodes` episodes of 1200 steps on the gyro rig of the hover task (the same
`training.fleet.Fleet`, so the same integration and termination), initial roll, pitch and
yaw uniform in ±80°, rates zero, all episodes as one batch; episode i is seeded seed + i.
Success = no termination (|φ|, |θ| or |ψ| > π/2). Rise time = the time from which |φ| and
|θ| stay below 0.05 rad to the end of the episode; the mean is over the successful
episodes that settle, and those that never settle are counted.

Position: each evaluation trajectory (sim.trajectories) from rest, level, at (0, 0, −0.02),
a new waypoint every 20 s, the floor carrying the vehicle; only the attitude and geofence
limits of SPEC §6 end a flight early, which is a failure. The trajectories fly as one batch
through a `Fleet` of the position task (the policy's observation layout, error integral
and previous action exactly as in training). Per waypoint: the steady-state error (mean
distance over the last 1 s of its segment) and the motor-command standard deviation over
the same second — per motor, and the largest of the four (`motor_std_rad_s`). The PID
baseline (sim.controllers.pid) flies the same trajectories through `sim.flight.fly` and
gives a report of the same shape.

Sensing: "ideal" (default) observes the true state, as the PID does; "trained" applies the
policy's training-time measurement chain (noise, latency, estimated velocities) from its
`task_config` metadata.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from policy.loader import Policy, load_policy
from policy.observation import TargetTrim, action_to_command, layout_from_names
from sim import rotations
from sim.controllers.pid import PIDConfig, PIDController
from sim.dynamics import Model
from sim.flight import Flight, fly
from sim.state import QUAT
from sim.trajectories import START_POSITION, TRAJECTORIES, Trajectory
from sim.vehicle import Vehicle, bundled_vehicle, load_vehicle
from training.fleet import Fleet, vehicle_rngs
from training.task_config import TaskConfig

EPISODE_STEPS = 1200
INITIAL_ATTITUDE_RAD = math.radians(80.0)
SETTLE_RAD = 0.05
WINDOW_S = 1.0
SENSING = ("ideal", "trained")
MOTOR_STD_STAT = ("largest over the four motors of each motor's standard deviation over the waypoint's "
                  "last 1 s")
_FOREVER = 10 ** 9


@dataclass(frozen=True)
class Setup:
    """What an evaluation runs: the policy (or None for the PID), the vehicle, warnings."""

    policy: Policy | None
    vehicle: Vehicle
    vehicle_path: str
    warnings: tuple[str, ...]
    trained_config: dict[str, Any]
    """The task configuration the policy was trained with (metadata task_config), {} if none."""
    vehicle_matches: bool | None = None
    """Whether the policy was trained on this vehicle (vehicle_sha256); None for the PID."""
    target_trim: TargetTrim = TargetTrim()
    """The set-point trim the policy is flown with: its metadata's unless overridden."""


def open_setup(task: str, policy_path: str | Path | None, vehicle_path: str | Path | None = None) -> Setup:
    """Load the policy and the vehicle; ValueError if the policy was trained for another task.

    Evaluating on a vehicle other than the training one (vehicle_sha256) is how robustness
    is tested: it warns, and the warning goes into the report.
    """
    vehicle_path = str(vehicle_path or bundled_vehicle("thesis"))
    vehicle = load_vehicle(vehicle_path)
    if policy_path is None:
        return Setup(None, vehicle, vehicle_path, (), {})
    policy = load_policy(policy_path)
    meta = policy.metadata
    if meta.task != task:
        raise ValueError(f"{policy_path}: the policy was trained for the {meta.task!r} task, "
                         f"not {task!r} (quad evaluate {meta.task} …)")
    layout_from_names(",".join(policy.obs_layout))      # ValueError for a layout we cannot build
    warnings = []
    if meta.vehicle_sha256 != vehicle.sha256():
        warnings.append(f"the policy was trained on another vehicle (vehicle_sha256 "
                        f"{meta.vehicle_sha256[:12]}…) than {vehicle_path} ({vehicle.sha256()[:12]}…): "
                        f"a robustness evaluation")
    act = vehicle.actuator
    if (meta.action_low_rad_s, meta.action_high_rad_s) != (float(act.min), float(act.max)):
        warnings.append(f"the policy's action range "
                        f"{meta.action_low_rad_s:g}…{meta.action_high_rad_s:g} differs from the "
                        f"vehicle's actuator {float(act.min):g}…{float(act.max):g}; "
                        f"actions are mapped onto the vehicle's")
    return Setup(policy, vehicle, vehicle_path, tuple(warnings), dict(meta.task_config),
                 meta.vehicle_sha256 == vehicle.sha256(), meta.target_trim)


def with_trim(setup: Setup, trim: TargetTrim) -> Setup:
    """The setup flying its policy with `trim` instead of its own target_trim: a self-contained
    policy's graph rebuilt around the same actor (training.export.rewrapped)."""
    policy = setup.policy
    if policy.metadata.in_graph:                 # the trim is part of the graph
        import onnx

        from training.export import rewrapped, set_metadata

        model, meta = rewrapped(onnx.load(str(policy.path)), trim)
        set_metadata(model, meta)
        policy = load_policy(policy.path, model=model.SerializeToString())
    return replace(setup, policy=policy, target_trim=trim)


def task_config(setup: Setup, task: str, sensing: str = "ideal", **overrides: Any) -> TaskConfig:
    """The task as the policy was trained on it (layout, period, integral clip), on the
    evaluation vehicle, no randomisation; the training's measurement chain if `sensing` is
    "trained"."""
    if sensing not in SENSING:
        raise ValueError(f"sensing {sensing!r}: must be one of {', '.join(SENSING)}")
    env, policy = setup.trained_config, setup.policy
    in_graph = policy.metadata.in_graph
    kw: dict[str, Any] = dict(vehicle=setup.vehicle_path,
                              layout=layout_from_names(",".join(policy.obs_layout)).name,
                              control_period_s=policy.control_period_s)
    for key in ("integral_limit_m_s", "integral_radius_m", "delta_limit_m", "substeps"):
        if key in env and not (key == "delta_limit_m" and "delta_limit" in in_graph):
            kw[key] = env[key]
    kw["target_trim"] = TargetTrim() if "target_trim" in in_graph else setup.target_trim
    if sensing == "trained":
        for key in ("noise", "estimated_velocities", "velocity_filter_tau_s", "runtime_estimator",
                    "estimator_prediction"):
            if key in env:
                kw[key] = env[key]
    return TaskConfig.for_task(task, **kw, **overrides)


# --- hover ---------------------------------------------------------------------------------------

def rise_times(t: np.ndarray, euler: np.ndarray, threshold: float = SETTLE_RAD) -> np.ndarray:
    """Per episode, the first time from which |φ| and |θ| stay below `threshold` to the end.

    t [K]; euler [N, K, 3] (or [K, 3]). NaN where the last sample is not below (never settled).
    """
    euler = np.asarray(euler, dtype=float)
    single = euler.ndim == 2
    below = np.all(np.abs(euler[..., :2]) < threshold, axis=-1).reshape(-1, euler.shape[-2])
    k = below.shape[1]
    above_rev = ~below[:, ::-1]
    last_above = np.where(above_rev.any(axis=1), k - 1 - np.argmax(above_rev, axis=1), -1)
    out = np.where(below[:, -1], np.asarray(t)[np.minimum(last_above + 1, k - 1)], np.nan)
    return out[0] if single else out


@dataclass
class HoverRun:
    """Every episode of a hover evaluation."""

    t: np.ndarray
    """[K + 1] s, tick 0 the initial state."""
    euler: np.ndarray
    """[N, K + 1, 3] roll, pitch, yaw [rad]; NaN after a termination."""
    terminated_step: np.ndarray
    """[N] the step whose state broke the attitude limit, −1 for a successful episode."""
    seeds: np.ndarray
    wall_s: float


def run_hover(setup: Setup, episodes: int = 100, seed: int = 0, steps: int | None = None,
              sensing: str = "ideal") -> HoverRun:
    """The hover protocol, all `episodes` at once on the hover task's rig. steps: per episode;
    default SPEC's 1200 at 50 Hz, i.e. 24 s, as many steps as that takes at the policy's period."""
    if steps is None:
        steps = round(EPISODE_STEPS * 0.02 / setup.policy.control_period_s)
    if episodes < 1 or steps < 1:
        raise ValueError(f"episodes and steps must be positive (got {episodes}, {steps})")
    config = task_config(setup, "hover", sensing, episode_steps=steps,
                         initial_attitude_rad=INITIAL_ATTITUDE_RAD)
    fleet = Fleet(config, episodes)
    seeds = seed + np.arange(episodes)
    fleet.reset(np.arange(episodes), [vehicle_rngs(int(s)) for s in seeds])
    policy_state = setup.policy.initial_state(episodes)
    euler = np.full((episodes, steps + 1, 3), np.nan)
    euler[:, 0] = rotations.to_euler(fleet.state[:, QUAT])
    ended = np.full(episodes, -1)
    clock = time.perf_counter()
    with np.errstate(all="ignore"):     # a terminated vehicle keeps tumbling, unobserved
        for k in range(1, steps + 1):
            action, policy_state = setup.policy.step(fleet.observe(), policy_state)
            _, terminated, _ = fleet.step(action)
            alive = ended < 0
            euler[alive, k] = rotations.to_euler(fleet.state[alive][:, QUAT])
            ended[alive & terminated] = k
            if (ended >= 0).all():
                break
    return HoverRun(np.arange(steps + 1) * config.control_period_s, euler, ended, seeds,
                    time.perf_counter() - clock)


def hover_report(run: HoverRun, threshold: float = SETTLE_RAD) -> dict[str, Any]:
    """SPEC §14's hover report, with the per-episode figures."""
    success = run.terminated_step < 0
    rise = rise_times(run.t, np.where(success[:, None, None], run.euler, 0.0), threshold)
    rise = np.where(success, rise, np.nan)
    settled = success & ~np.isnan(rise)
    n = len(success)
    return {
        "task": "hover",
        "episodes": n,
        "success_rate": float(success.mean()),
        "rise_time_s": float(rise[settled].mean()) if settled.any() else None,
        "rise_time_median_s": float(np.median(rise[settled])) if settled.any() else None,
        "rise_time_max_s": float(rise[settled].max()) if settled.any() else None,
        "successes": int(success.sum()),
        "settled": int(settled.sum()),
        "never_settled": int((success & ~settled).sum()),
        "episode_steps": len(run.t) - 1,
        "control_period_s": float(run.t[1] - run.t[0]),
        "initial_attitude_deg": math.degrees(INITIAL_ATTITUDE_RAD),
        "settle_threshold_rad": threshold,
        "per_episode": [{"seed": int(s), "success": bool(ok),
                         "terminated_step": None if ok else int(k),
                         "rise_time_s": None if math.isnan(r) else float(r)}
                        for s, ok, k, r in zip(run.seeds, success, run.terminated_step, rise)],
        "wall_s": run.wall_s,
    }


# --- position ------------------------------------------------------------------------------------

def waypoint_windows(t: np.ndarray, trajectory: Trajectory,
                     window_s: float = WINDOW_S) -> list[np.ndarray | None]:
    """Per waypoint, the ticks of the last `window_s` of its segment (None if the flight did not
    reach it): the rule of sim.trajectories.steady_state_errors."""
    t = np.asarray(t)
    out: list[np.ndarray | None] = []
    for i in range(len(trajectory.waypoints)):
        end = (i + 1) * trajectory.segment_s
        window = (t >= end - window_s - 1e-9) & (t < end - 1e-9)
        out.append(window if window.sum() and t[-1] >= end - window_s / 2 else None)
    return out


def motor_std(t: np.ndarray, command: np.ndarray, trajectory: Trajectory,
              window_s: float = WINDOW_S) -> np.ndarray:
    """[waypoints, 4]: each motor command's standard deviation over each waypoint's window (NaN
    where not reached)."""
    out = np.full((len(trajectory.waypoints), command.shape[1]), np.nan)
    for i, window in enumerate(waypoint_windows(t, trajectory, window_s)):
        if window is not None:
            out[i] = command[window].std(axis=0)
    return out


def run_position_policy(setup: Setup, trajectories: list[Trajectory], seed: int = 0,
                        sensing: str = "ideal") -> list[Flight]:
    """Fly the policy along each trajectory, all as one batch; one `Flight` each."""
    config = task_config(setup, "position", sensing, floor="carry", start_xy_m=0.0,
                         start_z_m=START_POSITION[2], initial_attitude_rad=0.0,
                         episode_steps=_FOREVER, target_period_steps=_FOREVER)
    if START_POSITION[:2] != (0.0, 0.0):
        raise AssertionError("the Fleet start is centred; START_POSITION moved")
    n, dt = len(trajectories), config.control_period_s
    fleet = Fleet(config, n)
    fleet.reset(np.arange(n), [vehicle_rngs(seed + i) for i in range(n)])
    length = np.array([int(round(tr.duration_s / dt)) for tr in trajectories])
    ticks = int(length.max())
    t = np.arange(ticks) * dt
    states = np.zeros((ticks, n, fleet.state.shape[1]))
    meas = np.zeros((ticks, n, 7))
    commands, targets = np.zeros((ticks, n, 4)), np.zeros((ticks, n, 3))
    completed = np.ones(n, bool)
    policy_state = setup.policy.initial_state(n)
    clock = time.perf_counter()
    with np.errstate(all="ignore"):
        for k in range(ticks):
            active = k < length
            if not active.any():
                break
            for i, trajectory in enumerate(trajectories):
                fleet.target[i] = trajectory.target(t[k])
            state = fleet.state
            out = fleet.terminated(state, rotations.to_euler(state[:, QUAT])) & active
            action, policy_state = setup.policy.step(fleet.observe(), policy_state)
            states[k], meas[k], targets[k] = state, fleet.sensing.delayed()[:, :7], fleet.target
            commands[k] = action_to_command(action, fleet.cmd_low, fleet.cmd_high)
            completed[out] = False
            length[out] = k + 1
            fleet.step(action)
            last = completed & (length == k + 1)
            if last.any():      # the state a flight's last step leads to must be within limits too
                after = fleet.state
                completed[last & fleet.terminated(after, rotations.to_euler(after[:, QUAT]))] = False
    wall = time.perf_counter() - clock
    info = {"controller": "policy", "policy": str(setup.policy.path), "seed": seed, "sensing": sensing}
    return [Flight(tr, dt, t[:m], states[:m, i], meas[:m, i, :3], meas[:m, i, 3:7], commands[:m, i],
                   targets[:m, i], bool(completed[i]), wall / n, None, dict(info))
            for i, (tr, m) in enumerate(zip(trajectories, length))]


def run_position_pid(setup: Setup, trajectories: list[Trajectory], period_s: float = 0.02) -> list[Flight]:
    """The PID baseline on the same protocol (sim.flight.fly: true state, floor carrying)."""
    model = Model.from_vehicle(setup.vehicle, period_s)      # a motor_delay keeps commands per period
    flights = []
    for trajectory in trajectories:
        controller = PIDController(setup.vehicle, PIDConfig(period_s=period_s))
        flight = fly(model, controller, trajectory, period_s=period_s)
        flight.info["controller"] = "pid"
        flights.append(flight)
    return flights


def _num(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def trajectory_report(flight: Flight) -> dict[str, Any]:
    """One trajectory's entry of SPEC §14's position report."""
    errors = flight.steady_state_errors()
    stds = motor_std(flight.t, flight.command, flight.trajectory)
    reached = not np.isnan(errors).any()
    return {
        "steady_state_error_m": [_num(e) for e in errors],
        "max_steady_state_error_m": float(errors.max()) if reached and flight.completed else None,
        "motor_std_rad_s": [None if np.isnan(row).all() else float(row.max()) for row in stds],
        "motor_std_per_motor_rad_s": [None if np.isnan(row).all() else [float(s) for s in row]
                                      for row in stds],
        "completed": bool(flight.completed),
        "ticks": len(flight.t),
        "waypoints": [list(w) for w in flight.trajectory.waypoints],
    }


def position_report(flights: list[Flight], controller: str) -> dict[str, Any]:
    """SPEC §14's position report over the flown trajectories."""
    per = {f.trajectory.name: trajectory_report(f) for f in flights}
    worst = [r["max_steady_state_error_m"] for r in per.values()]
    return {
        "task": "position",
        "controller": controller,
        "trajectories": per,
        "max_steady_state_error_m": None if None in worst else max(worst),
        "all_completed": all(r["completed"] for r in per.values()),
        "motor_std_stat": MOTOR_STD_STAT,
        "window_s": WINDOW_S,
        "wall_s": sum(f.wall_s for f in flights),
    }


def select_trajectories(name: str) -> list[Trajectory]:
    """"all" or one name of sim.trajectories.TRAJECTORIES."""
    if name == "all":
        return list(TRAJECTORIES.values())
    if name not in TRAJECTORIES:
        raise ValueError(f"unknown trajectory {name!r} (known: all, {', '.join(TRAJECTORIES)})")
    return [TRAJECTORIES[name]]


# --- plots ---------------------------------------------------------------------------------------

def plot_hover(run: HoverRun, path, episodes: int = 5, title: str = "") -> Path:
    """Roll, pitch and yaw over time of the first few episodes (thesis figure 7.3)."""
    from sim.plots import pyplot, save_figure
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for j, name in enumerate(("roll φ", "pitch θ", "yaw ψ")):
        for i in range(min(episodes, len(run.seeds))):
            axes[j].plot(run.t, np.rad2deg(run.euler[i, :, j]), linewidth=0.9, label=f"seed {run.seeds[i]}")
        if j < 2:
            for sign in (-1, 1):
                axes[j].axhline(sign * np.rad2deg(SETTLE_RAD), color="k", linestyle=":", linewidth=0.7)
        axes[j].set_ylabel(f"{name} [deg]")
    axes[0].legend(loc="upper right", ncol=min(episodes, 5), fontsize=8)
    axes[-1].set_xlabel("time [s]")
    return save_figure(plt, fig, axes, path, title)
