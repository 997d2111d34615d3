"""Software in the loop: the flight runtime flies the simulator, each in its own process.

`sitl.simulator` runs the vehicle, its motion capture (noise, latency, lost frames) and a
scripted ground station that sends the scenario's targets and `arm` once the runtime says it
is ready; the runtime is the real `flight-runtime` with driver `sim://`, configured from
`--config` (default firmware_py/configs/sitl.yaml) with free loopback ports. When the
flight is over the runtime gets SIGTERM, and DIR/report.json is written (SPEC §14:
completed, per-waypoint steady-state error of the true position, estimator RMSE against the
true state while flying, tick statistics, the supervisor's events), with the runtime's flight
log under DIR/logs, the simulator's truth.csv, and plots. Waypoint times count from `arm`.
The exit status is 0 only when the flight completed (every waypoint reached and held within
0.1 m, never terminated, within SPEC §6's limits); 1 when it did not (report.json's
`end_reason` and `reason` say why) or a process failed; 2 for bad options.

With --secure it runs as the drone does (docs/security.md): keys made on the fly in
DIR/keys, Zenoh with mutual TLS and access control, MAVLink signed both ways; report.json's
`security` holds what the runtime and the ground station counted.

example:
  quad sitl --scenario square_z --policy pid --lockstep --out demo/sitl
  quad sitl --scenario square_z --lockstep --secure --out runs/secure
  quad sitl --scenario dropout --policy policy/models/position.onnx --lockstep --out runs/dropout
  sitl-bench --scenario hover --policy pid --duration 60 --out runs/sitl-rt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sitl.launch import DEFAULT_CONFIG, DEFAULT_POLICY, DEFAULT_VEHICLE, SIGNING_KEY_FILE, fly
from sitl.simulator import SCENARIOS
from tools.keys import make_certificates, make_mavlink_key
from tools.view_cmd import add_skip_option, write_beside

SITL_PEERS = ("drone", "ground", "mocap")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="square_z", choices=sorted(SCENARIOS),
                        help="what to fly: hover, a SPEC §7 trajectory, or a fault (dropout, "
                             "dropout_short, latency_spike, weak_motor, gust); default square_z")
    parser.add_argument("--policy", default=str(DEFAULT_POLICY), metavar="P.onnx|pid",
                        help="the actor to fly (a hover policy only through the hover scenarios), "
                             "or 'pid' for the PID baseline on the estimate "
                             "(default: policy/models/position.onnx)")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for report.json, logs and plots")
    parser.add_argument("--lockstep", action="store_true",
                        help="tick on the simulator's frames (deterministic, faster than real time); "
                             "default: real time, for timing")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="trajectory seconds to fly after arming (default: the whole scenario)")
    parser.add_argument("--segment-s", type=float, metavar="S",
                        help="seconds each waypoint is held (default: the scenario's, 20 s)")
    parser.add_argument("--vehicle", default=str(DEFAULT_VEHICLE),
                        metavar="V.yaml", help="the simulated vehicle, also the runtime's (default thesis)")
    parser.add_argument("--config", default=str(DEFAULT_CONFIG), metavar="RUNTIME.yaml",
                        help="runtime configuration to start from; its endpoints, policy, vehicle, "
                             "driver, log_dir and lockstep are replaced (default: the bundled SITL one)")
    parser.add_argument("--pose-rate-hz", type=float, default=100.0, metavar="HZ",
                        help="motion-capture frames per second in real time (lockstep: one per tick)")
    parser.add_argument("--pos-sigma-m", type=float, default=0.0005, metavar="M",
                        help="motion-capture position noise, per axis (default 0.5 mm)")
    parser.add_argument("--att-sigma-deg", type=float, default=0.2, metavar="DEG",
                        help="motion-capture attitude noise, per axis (default 0.2 deg)")
    parser.add_argument("--latency-s", type=float, default=0.0, metavar="S",
                        help="fixed delivery delay of every pose (default 0)")
    parser.add_argument("--drop", type=float, default=0.0, metavar="FRACTION",
                        help="fraction of frames lost at random (default 0)")
    parser.add_argument("--seed", type=int, default=0, help="seed of noise and drops (default 0)")
    parser.add_argument("--timeout", type=float, default=900.0, metavar="S",
                        help="wall-clock limit of the whole run (default 900 s)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument("--secure", action="store_true",
                        help="the whole chain secured as on the drone: new keys in DIR/keys (quad keys), "
                             "Zenoh mutual TLS with access control (the simulator's motion capture and "
                             "ground station as the mocap and ground peers), signed MAVLink")
    add_skip_option(parser, "DIR/flight.html")



def print_report(report: dict) -> None:
    errors = report["steady_state_error_m"]
    print(f"SITL {report['scenario']} ({report['controller']}, "
          f"{'lockstep' if report['lockstep'] else 'real time'}): "
          f"completed {report['completed']}, {report['tick']['ticks']} ticks in {report['wall_s']:.1f} s")
    if not report["completed"]:
        print(f"not completed ({report['end_reason']}): {report['reason']}")
    print("waypoint  steady-state error [m]")
    for i, e in enumerate(errors):
        print(f"{i + 1:>8}  {'-' if e is None else f'{e:.4f}'}")
    worst = report["max_steady_state_error_m"]
    print(f"     max  {'-' if worst is None else f'{worst:.4f}'}")
    est, tick = report["estimator"], report["tick"]
    fmt = lambda v: "-" if v is None else f"{v:.4f}"                       # noqa: E731
    print(f"estimator RMSE: velocity {fmt(est['vel_rmse_mps'])} m/s, "
          f"rates {fmt(est['rate_rmse_radps'])} rad/s")
    print(f"tick: compute p50 {fmt(tick['compute_p50_ms'])} ms, p99 {fmt(tick['compute_p99_ms'])} ms, "
          f"jitter p99 {fmt(tick['jitter_p99_ms'])} ms, deadline misses {tick['deadline_misses']}")
    for event in report["events"]:
        t = "-" if event["t"] is None else f"{event['t']:.2f}"
        print(f"  t={t} s  {event['from']} -> {event['mode']}  {event['reason'] or ''}")


def make_keys(out: Path) -> Path:
    """A fresh CA, drone/ground/mocap certificates and a MAVLink signing key in OUT/keys (an
    earlier run's are replaced: each run has its own)."""
    keys = out / "keys"
    make_certificates(keys, SITL_PEERS, force=True)
    make_mavlink_key(keys / SIGNING_KEY_FILE, force=True)
    return keys


def run(args: argparse.Namespace) -> int:
    if args.secure:
        args.keys = make_keys(Path(args.out))
    try:
        report = fly(args)
    except RuntimeError as exc:
        print(f"quad sitl: {exc}", file=sys.stderr)
        return 1
    print_report(report)
    if not args.no_view:
        write_beside(Path(args.out) / "flight.html", [report["flight_log"]],
                     f"SITL {report['scenario']} ({report['controller']})")
    print(f"wrote {Path(args.out) / 'report.json'}")
    return 0 if report["completed"] else 1
