"""Evaluate a policy (or the PID baseline) on the protocol of SPEC §7 and write its report.

hover: 100 episodes (--episodes) of 1200 steps (24 s; at another control period, as many
steps as 24 s takes) on the gyro rig from roll, pitch, yaw uniform in ±80°; success = no
attitude termination; rise time = time until |φ| and |θ| stay below 0.05 rad (mean over
the successful episodes that settle).
position: each evaluation trajectory from rest at (0, 0, -0.02), a new waypoint every
20 s, the floor carrying the vehicle; only the attitude and geofence limits end a flight
early (a failure). Per waypoint: the steady-state error (mean distance over its last
second) and the motor-command standard deviation over that second (largest of the four
motors). No exploration noise; deterministic from --seed. The report is SPEC §14's JSON;
a policy trained on another vehicle than --vehicle is evaluated with a warning (a
robustness test), recorded in the report. Exit 0 once the report is written, whatever
the policy scored.

example:
  quad evaluate hover --policy policy/models/hover.onnx --json hover.json --plots figs/
  quad evaluate position --policy policy/models/position.onnx --trajectory all --json pos.json
  quad evaluate position --controller pid --json pid.json      # the classical baseline
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from policy.observation import TargetTrim
from sim.trajectories import TRAJECTORIES
from tools.trim_args import add_trim_arguments
from training import evaluate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", choices=("hover", "position"), help="which protocol of SPEC §7")
    parser.add_argument("--policy", metavar="P.onnx", help="exported policy (SPEC §8); its task must match")
    parser.add_argument("--controller", choices=("policy", "pid"), default="policy",
                        help="policy (default) or pid: the PID baseline on the same protocol "
                             "(position only, no --policy)")
    parser.add_argument("--episodes", type=int, default=100, metavar="N",
                        help="hover episodes (default: 100)")
    parser.add_argument("--trajectory", default="all", choices=["all", *TRAJECTORIES],
                        help="position: one evaluation trajectory or all (default: all)")
    parser.add_argument("--vehicle", metavar="V.yaml",
                        help="vehicle to evaluate on (default: the bundled thesis vehicle); its effects "
                             "are simulated")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the initial attitudes (episode i: seed + i) and of any sensing noise "
                             "(default: 0)")
    parser.add_argument("--sensing", choices=evaluate.SENSING, default="ideal",
                        help="ideal: the policy sees the true state (default); trained: the measurement "
                             "chain it was trained with (noise, latency, estimated velocities)")
    add_trim_arguments(parser, "overrides the policy's own (metadata target_trim; 0 0: none)")
    parser.add_argument("--json", required=True, metavar="OUT.json", help="report to write (SPEC §14)")
    parser.add_argument("--plots", metavar="DIR",
                        help="also write figures (thesis 7.3; 7.9-7.12, appendix A)")
    parser.add_argument("--logs", metavar="DIR", help="position: also write each flight as a SPEC §10 log")


def _fmt(x, spec: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def print_hover(report: dict) -> None:
    print(f"{'episodes':>8} {'success':>8} {'rise time [s]':>14} {'median':>7} {'max':>6} "
          f"{'settled':>8} {'never settled':>14}")
    print(f"{report['episodes']:>8} {report['success_rate']:>8.0%} {_fmt(report['rise_time_s'], '.3f'):>14} "
          f"{_fmt(report['rise_time_median_s'], '.3f'):>7} {_fmt(report['rise_time_max_s'], '.2f'):>6} "
          f"{report['settled']:>8} {report['never_settled']:>14}")


def print_position(report: dict) -> None:
    print(f"{'trajectory':>10} {'completed':>9} {'max ss error [m]':>17}  "
          f"per waypoint [m] / motor std [rad/s]")
    for name, r in report["trajectories"].items():
        errors = " ".join(_fmt(e) for e in r["steady_state_error_m"])
        stds = " ".join(_fmt(s, ".2f") for s in r["motor_std_rad_s"])
        print(f"{name:>10} {'yes' if r['completed'] else 'NO':>9} {_fmt(r['max_steady_state_error_m']):>17}  "
              f"{errors} / {stds}")


def run(args: argparse.Namespace) -> int:
    pid = args.controller == "pid"
    if pid and (args.task != "position" or args.policy):
        raise ValueError("--controller pid evaluates the PID baseline on the position protocol, "
                         "without --policy")
    if not pid and not args.policy:
        raise ValueError("--policy P.onnx is required (or --controller pid for the baseline, position only)")
    setup = evaluate.open_setup(args.task, None if pid else args.policy, args.vehicle)
    if args.trim is None and (args.trim_radius is not None or args.trim_limit is not None):
        raise ValueError("--trim-radius and --trim-limit need --trim KXY KZ")
    if args.trim is not None:
        if pid or args.task != "position":
            raise ValueError("--trim trims a position policy's target")
        trim = TargetTrim.from_gains(args.trim, args.trim_radius, args.trim_limit)
        setup = evaluate.with_trim(setup, trim)
    for warning in setup.warnings:
        print(f"warning: {warning}")
    clock = time.perf_counter()
    if args.task == "hover":
        hover = evaluate.run_hover(setup, args.episodes, args.seed, sensing=args.sensing)
        report = evaluate.hover_report(hover)
    else:
        trajectories = evaluate.select_trajectories(args.trajectory)
        if pid:
            flights = evaluate.run_position_pid(setup, trajectories)
        else:
            flights = evaluate.run_position_policy(setup, trajectories, args.seed, args.sensing)
        report = evaluate.position_report(flights, args.controller)
    wall = time.perf_counter() - clock
    report.update({"policy": None if pid else str(args.policy),
                   "policy_metadata": None if pid else {k: getattr(setup.policy.metadata, k) for k in
                                                        ("task", "reward", "vehicle_sha256", "train_steps",
                                                         "seed", "control_period_s")},
                   "vehicle": setup.vehicle_path, "vehicle_sha256": setup.vehicle.sha256(),
                   "vehicle_matches_policy": None if pid else setup.vehicle_matches,
                   "warnings": list(setup.warnings), "seed": args.seed,
                   "sensing": "ideal" if pid else args.sensing, "evaluate_wall_s": wall})
    if setup.target_trim.enabled:
        report["target_trim"] = setup.target_trim.to_dict()
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    who = "PID baseline" if pid else args.policy
    print(f"{args.task} evaluation of {who} on {setup.vehicle.name} ({wall:.1f} s); report written to {out}")
    if args.task == "hover":
        print_hover(report)
    else:
        print_position(report)
        print(f"motor std: {evaluate.MOTOR_STD_STAT}")
    if args.plots:
        from sim.plots import plot_flight
        folder = Path(args.plots)
        if args.task == "hover":
            paths = [evaluate.plot_hover(hover, folder / "hover_attitude.png",
                                         title=f"hover from ±80°: roll, pitch, yaw ({who})")]
        else:
            paths = [plot_flight(f, folder / f"position_{f.trajectory.name}.png",
                                 title=f"{f.trajectory.name}: {who} on {setup.vehicle.name}")
                     for f in flights]
        print(f"plots written: {', '.join(str(p) for p in paths)}")
    if args.logs and args.task == "position":
        from sim.dynamics import Model
        from sim.flight import save_flight
        model = Model.from_vehicle(setup.vehicle)
        for f in flights:
            save_flight(f, Path(args.logs) / f"{f.trajectory.name}.csv", model,
                        "pid" if pid else str(args.policy))
        print(f"logs written to {args.logs}")
    return 0
