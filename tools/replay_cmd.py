"""Replay a flight log's motor commands open loop through the model.

The model starts from the log's first measured state (pose as measured, velocities and
rates differentiated from the first samples) and is driven by the logged commands, each
held until the next row. With --horizon S it re-starts from the measurement every S
seconds, which keeps an unstable vehicle's open-loop drift short enough to compare.
Each start's velocities and rates are differentiated from the pose, then fitted so that
the model matches the next --fit-window seconds of poses. The simulated flight is
written in the same SPEC §10 schema, plus a `restart` column.

example:
  quad replay flight.csv --vehicle sim/vehicles/thesis.yaml --out replay.csv --horizon 1
"""

from __future__ import annotations

import argparse

import numpy as np

from sim.dynamics import Model
from sim.flightlog import read_log, write_log
from sim.replay import replay
from sim.vehicle import load_vehicle


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG.csv", help="flight log (SPEC §10) to replay")
    parser.add_argument("--vehicle", required=True, metavar="V.yaml",
                        help="vehicle model to replay through (its effects included)")
    parser.add_argument("--out", required=True, metavar="SIM.csv", help="simulated flight to write")
    parser.add_argument("--horizon", type=float, metavar="S",
                        help="re-start from the measured state every S seconds (default: never)")
    parser.add_argument("--fit-window", type=float, default=0.2, metavar="S",
                        help="fit each start's velocities and rates to the next S seconds of poses "
                             "(default: 0.2; 0: differentiate the pose only)")
    parser.add_argument("--plot", metavar="PNG", help="also plot measured against simulated")


def run(args: argparse.Namespace) -> int:
    log = read_log(args.log)
    vehicle = load_vehicle(args.vehicle)
    simulated = replay(Model.from_vehicle(vehicle), log, horizon_s=args.horizon,
                       fit_window_s=args.fit_window)
    sidecar = {"kind": "replay", "source_log": str(args.log), "vehicle": vehicle.to_mapping(),
               "vehicle_file": vehicle.source, "vehicle_sha256": vehicle.sha256(),
               "horizon_s": args.horizon}
    path = write_log(args.out, simulated, sidecar)
    error = np.linalg.norm(log.position - np.column_stack([simulated[c] for c in "xyz"]), axis=1)
    restarts = int(simulated["restart"].sum())
    print(f"replayed {len(log)} rows ({log.t[-1] - log.t[0]:.2f} s, {restarts} start(s) from the "
          f"measurement) through {vehicle.name}: written to {path}")
    print(f"position error: rms {np.sqrt(np.mean(error**2)):.4f} m, max {error.max():.4f} m")
    if args.plot:
        from sim.plots import plot_replay
        title = f"{log.path.name}: measured vs {vehicle.name}"
        print(f"plot written to {plot_replay(log, simulated, args.plot, title=title)}")
    return 0
