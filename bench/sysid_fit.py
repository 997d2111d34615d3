"""`quad sysid fit` speed: a 60 s, 50 Hz flight, two free parameters (issue target ≤ 30 s).

The flight: the PID baseline along the square_z waypoints, 12 s each (60 s), with
motion-capture noise (σ 0.5 mm, 0.2°) and 5 % lost frames, generated with the thesis
vehicle; the fit starts from Ixx and Iyy at 10× their value (the thesis' check). The
median of several runs of `sysid.fit.fit` (log reading and window cutting included).
Run with no arguments; `--json OUT` also writes the figures as one flat JSON object.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path

from _common import parser as bench_parser

from sim.controllers.pid import PIDController
from sim.dynamics import Model
from sim.flight import MocapNoise, fly, save_flight
from sim.flightlog import read_log
from sim.trajectories import TRAJECTORIES, Trajectory
from sim.vehicle import bundled_vehicle, load_vehicle
from sysid.fit import fit


def main() -> None:
    parser = bench_parser(__doc__, runs=3)
    args = parser.parse_args()
    truth = load_vehicle(bundled_vehicle("thesis"))
    trajectory = Trajectory("square_z_60s", TRAJECTORIES["square_z"].waypoints, segment_s=12.0)
    flight = fly(Model.from_vehicle(truth), PIDController(truth), trajectory, seed=1,
                 mocap_noise=MocapNoise(), drop_frames=0.05)
    start = dataclasses.replace(truth, inertia_kgm2=(10 * truth.inertia_kgm2[0], 10 * truth.inertia_kgm2[1],
                                                     truth.inertia_kgm2[2]))
    times, result = [], None
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "flight.csv"
        save_flight(flight, path, Model.from_vehicle(truth), "pid")
        for _ in range(args.runs):
            clock = time.perf_counter()
            result = fit([read_log(path)], start, ["ixx", "iyy"])
            times.append(time.perf_counter() - clock)
    seconds = statistics.median(times)
    errors = {p.name: p.estimate / truth.inertia_kgm2[i] - 1 for i, p in enumerate(result.parameters)}
    print(f"sysid fit, 60 s / 50 Hz flight, free ixx, iyy from 10x: median {seconds:.2f} s "
          f"(runs: {', '.join(f'{t:.2f}' for t in times)}), {result.iterations} iterations")
    for p in result.parameters:
        print(f"  {p.name}: {p.estimate:.6f} ± {p.standard_error:.6f} (true {truth.inertia_kgm2[0]:.6f}, "
              f"error {errors[p.name]:+.2%})")
    if args.json:
        Path(args.json).write_text(json.dumps({"seconds_per_60s_log_2_params": seconds,
                                               "ixx_relative_error": errors["ixx"],
                                               "iyy_relative_error": errors["iyy"],
                                               "iterations": result.iterations}, indent=2) + "\n")


if __name__ == "__main__":
    main()
