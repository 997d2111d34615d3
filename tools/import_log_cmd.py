"""Import another program's flight log as a SPEC §10 flight log (CSV + JSON sidecar).

NanoBench CSV (Crazyflie 2.1 + Vicon): z-up world and scalar-last quaternions to NED
and scalar-first, Bitcraze motor numbers to ours, IMU to SI units in FRD. PX4 ULog:
pose from the estimator (vehicle_local_position + vehicle_attitude) or from motion
capture, motors from actuator_outputs, resampled to the pose's timestamps. Rows that
cannot be used are dropped and counted by reason in the sidecar; lost frames stay gaps.

example:
  quad import-log --format nanobench ../shared/data/nanobench/B7_oval_medium_rep3.csv --out b7.csv
  quad import-log --format ulog flight.ulg --out flight.csv --pose mocap --vehicle my_quad.yaml
"""

from __future__ import annotations

import argparse

from sim.importers import ImportedFlight
from sim.vehicle import bundled_vehicle, load_vehicle
from tools.view_cmd import add_skip_option, write_beside

FORMATS = ("nanobench", "ulog")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN", help="the log to import (NanoBench .csv or PX4 .ulg)")
    parser.add_argument("--format", required=True, choices=FORMATS,
                        help="format of IN: nanobench (Crazyflie + Vicon CSV) or ulog (PX4)")
    parser.add_argument("--out", required=True, metavar="LOG.csv",
                        help="flight log to write; its sidecar LOG.json goes beside it")
    parser.add_argument("--vehicle", metavar="V.yaml",
                        help="vehicle the commands are meant for, recorded in the sidecar "
                             "(default: sim/vehicles/crazyflie21.yaml for nanobench, none for ulog)")
    parser.add_argument("--floor-height", default="rest", metavar="rest|M",
                        help="nanobench: Vicon height [m, z up] that becomes the floor z = 0; "
                             "'rest' (default): where the vehicle rests before take-off")
    parser.add_argument("--pose", default="estimator", choices=("estimator", "mocap"),
                        help="ulog: position and attitude from PX4's estimator (vehicle_local_position "
                             "+ vehicle_attitude, default) or from motion capture "
                             "(vehicle_mocap_odometry / vehicle_visual_odometry)")
    parser.add_argument("--outputs", default="auto", metavar="auto|pwm|normalised",
                        help="ulog: unit of actuator_outputs: pwm (µs, 1000..2000), normalised (0..1), "
                             "or auto (pwm when the values exceed 10, default)")
    add_skip_option(parser, "LOG.html beside the log")


def floor_height(text: str) -> float | None:
    if text == "rest":
        return None
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"--floor-height must be 'rest' or a height in metres, got {text!r}") from None


def import_flight(args: argparse.Namespace) -> ImportedFlight:
    """The chosen importer applied to args.input (importers load lazily: pyulog only for ulog)."""
    if args.format == "nanobench":
        from sim.importers.nanobench import NanoBenchOptions, import_nanobench
        vehicle = load_vehicle(args.vehicle or bundled_vehicle("crazyflie21"))
        return import_nanobench(args.input, NanoBenchOptions(floor_height_m=floor_height(args.floor_height)),
                                vehicle)
    from sim.importers.ulog import ULogOptions, import_ulog
    vehicle = load_vehicle(args.vehicle) if args.vehicle else None
    return import_ulog(args.input, ULogOptions(pose=args.pose, outputs=args.outputs), vehicle)


def run(args: argparse.Namespace) -> int:
    flight = import_flight(args)
    path = flight.write(args.out)
    t = flight.columns["t"]
    side = flight.sidecar
    print(f"imported {len(flight)} of {side['rows_read']} rows ({t[-1] - t[0]:.2f} s, "
          f"{side['gaps']} gap(s) of lost frames) from {args.input} ({args.format}): written to {path}")
    for reason, count in flight.dropped_rows.most_common():
        print(f"  dropped {count} row(s): {reason}")
    optional = side.get("optional_columns") or []
    print(f"  optional columns: {', '.join(optional) if optional else 'none'}")
    if not args.no_view:
        write_beside(path.with_suffix(".html"), [path], f"{args.input} ({args.format})", keep=[args.input])
    return 0
