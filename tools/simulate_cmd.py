"""Fly a closed-loop simulated flight along an evaluation trajectory and log it.

The flight starts level and at rest on the floor point (0, 0, -0.02) of SPEC §7, a new
waypoint every 20 s; the log is a SPEC §10 CSV with a JSON sidecar, and the
steady-state error of every waypoint (mean distance over its last second) is printed.

With `--policy P.onnx` a position policy (SPEC §8) flies instead of the PID, at its own
control period, shown the simulator's state (measured pose, true velocities and rates).

example:
  quad simulate --vehicle sim/vehicles/thesis.yaml --trajectory square_z \\
      --controller pid --out flight.csv --plot flight.png
  quad simulate --vehicle sim/vehicles/thesis.yaml --trajectory square_z \\
      --policy policy/models/position.onnx --out flight.csv
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict
from typing import TYPE_CHECKING

from sim.controllers.pid import PIDConfig, PIDController
from sim.dynamics import Model
from sim.flight import MocapNoise, fly, save_flight
from sim.trajectories import TRAJECTORIES, get_trajectory
from sim.vehicle import load_vehicle
from tools.view_cmd import add_skip_option, write_beside

if TYPE_CHECKING:
    from policy.pilot import PolicyPilot

MAX_TICKS = 1_000_000
"""The most control periods of one flight (about 5 minutes of simulation, 250 MB of arrays)."""
MAX_SUBSTEPS = 1000
MAX_RK4_STEPS = 10_000_000
"""The most RK4 steps of one flight: control periods × --substeps."""

CONTROLLERS = {"pid": "cascaded PD position/attitude controller (thesis §3.5), gains for the period"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicle", required=True, metavar="V.yaml",
                        help="vehicle file (SPEC §3), e.g. sim/vehicles/thesis.yaml; its effects are "
                             "simulated")
    parser.add_argument("--trajectory", required=True, choices=list(TRAJECTORIES),
                        help="evaluation trajectory of SPEC §7")
    parser.add_argument("--controller", default="pid", choices=list(CONTROLLERS),
                        help="controller to fly with (default: pid)")
    parser.add_argument("--policy", metavar="P.onnx",
                        help="fly this position policy (an exported actor, SPEC §8) instead of the "
                             "controller, at its own control period")
    parser.add_argument("--out", required=True, metavar="LOG.csv",
                        help="flight log to write; the sidecar LOG.json goes beside it")
    parser.add_argument("--seed", type=int, default=0, help="seed of the measurement noise (default: 0)")
    parser.add_argument("--mocap-noise", action="store_true",
                        help="add motion-capture noise to the measured pose (σ 0.5 mm, 0.2°)")
    parser.add_argument("--drop-frames", type=float, default=0.0, metavar="FRACTION",
                        help="lose this fraction of motion-capture frames at random: the controller "
                             "holds its command over a lost frame, which has no row in the log "
                             "(default: 0)")
    parser.add_argument("--period", type=float, default=None, metavar="S",
                        help="control period in seconds, commands held over it: at most the "
                             f"trajectory's duration and at least 1/{MAX_TICKS:,} of it "
                             "(default: 0.02, a policy's own)")
    parser.add_argument("--substeps", type=int, default=1, metavar="N",
                        help=f"RK4 sub-steps per control period, 1 to {MAX_SUBSTEPS}, and at most "
                             f"{MAX_RK4_STEPS:,} in the flight (default: 1)")
    parser.add_argument("--plot", metavar="PNG", help="also write a plot of the flight")
    add_skip_option(parser, "LOG.html beside the log")


def print_errors(flight) -> None:
    errors = flight.steady_state_errors()
    print(f"{'waypoint':>8}  {'x':>6} {'y':>6} {'z':>6}  {'steady-state error [m]':>22}")
    for i, (wp, err) in enumerate(zip(flight.trajectory.waypoints, errors)):
        shown = "not reached" if math.isnan(err) else f"{err:.4f}"
        print(f"{i + 1:>8}  {wp[0]:6.2f} {wp[1]:6.2f} {wp[2]:6.2f}  {shown:>22}")
    worst = max((e for e in errors if not math.isnan(e)), default=math.nan)
    status = "completed" if flight.completed else "ENDED EARLY (attitude or geofence limit)"
    print(f"max steady-state error {worst:.4f} m; flight {status}; "
          f"{len(flight.t)} ticks simulated in {flight.wall_s:.2f} s")


def check_arguments(args: argparse.Namespace, duration_s: float) -> None:
    """Every numeric option finite and within bounds that let a flight of `duration_s` run."""
    period = args.period
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"--period {period:g}: must be a finite, positive number of seconds")
    if period > duration_s:
        raise ValueError(f"--period {period:g}: longer than the {duration_s:g} s flight of "
                         f"--trajectory {args.trajectory} (not one control period)")
    ticks = round(duration_s / period)
    if ticks > MAX_TICKS:
        raise ValueError(f"--period {period:g}: {ticks:,} control periods in the {duration_s:g} s "
                         f"flight, more than {MAX_TICKS:,} (at least {duration_s / MAX_TICKS:g} s)")
    if not 1 <= args.substeps <= MAX_SUBSTEPS:
        raise ValueError(f"--substeps {args.substeps}: must be 1 to {MAX_SUBSTEPS}")
    if ticks * args.substeps > MAX_RK4_STEPS:
        raise ValueError(f"--substeps {args.substeps} with --period {period:g}: "
                         f"{ticks * args.substeps:,} RK4 steps, more than {MAX_RK4_STEPS:,}")
    if not 0.0 <= args.drop_frames < 1.0:             # also refuses NaN
        raise ValueError(f"--drop-frames {args.drop_frames:g}: must be a fraction in [0, 1)")
    if args.seed < 0:
        raise ValueError(f"--seed {args.seed}: must not be negative")


def policy_pilot(args: argparse.Namespace, vehicle) -> tuple[PolicyPilot, dict]:
    """The pilot of --policy, its period in args.period (refusing another), and what the
    log's sidecar records of it; a policy trained on another vehicle is flown with a warning."""
    from policy.loader import load_policy
    from policy.pilot import PolicyPilot

    policy = load_policy(args.policy)
    own = policy.control_period_s
    if args.period is not None and not math.isclose(args.period, own, rel_tol=1e-9):
        raise ValueError(f"--period {args.period:g}: the policy {args.policy} runs every {own:g} s")
    args.period = own
    pilot = PolicyPilot(policy)
    mismatch = policy.metadata.mismatch(vehicle)
    if mismatch is not None:
        print(f"warning: {mismatch} (flown anyway: a robustness test)")
    meta = policy.metadata
    return pilot, {"policy": str(args.policy), "policy_metadata": {
        "task": meta.task, "reward": meta.reward, "vehicle_sha256": meta.vehicle_sha256,
        "train_steps": meta.train_steps, "seed": meta.seed, "control_period_s": meta.control_period_s}}


def run(args: argparse.Namespace) -> int:
    trajectory = get_trajectory(args.trajectory)
    vehicle = load_vehicle(args.vehicle)
    if args.policy:
        controller, record = policy_pilot(args, vehicle)
        name = f"policy {args.policy}"
    else:
        args.period = 0.02 if args.period is None else args.period
        name = args.controller
    check_arguments(args, trajectory.duration_s)
    if not args.policy:
        controller = PIDController(vehicle, PIDConfig(period_s=args.period))
        record = {"pid_config": asdict(controller.config)}
    model = Model.from_vehicle(vehicle, period_s=args.period)
    flight = fly(model, controller, trajectory, period_s=args.period,
                 substeps=args.substeps, seed=args.seed,
                 mocap_noise=MocapNoise() if args.mocap_noise else None, drop_frames=args.drop_frames)
    path = save_flight(flight, args.out, model, "policy" if args.policy else args.controller, record)
    print(f"{vehicle.name} on {args.trajectory} with {name}: log written to {path}")
    print_errors(flight)
    title = f"{vehicle.name}: {args.trajectory}, {name}"
    if not args.no_view:
        write_beside(path.with_suffix(".html"), [path], title, keep=[args.plot] if args.plot else [])
    if args.plot:
        from sim.plots import plot_flight
        print(f"plot written to {plot_flight(flight, args.plot, title=title)}")
    return 0 if flight.completed else 1
