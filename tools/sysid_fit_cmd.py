"""`quad sysid fit`: step 2 of system identification, the model fine-tuned to flight logs."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

from sim.dynamics import Model
from sim.flightlog import check_not_overwriting, read_log, sidecar_path
from sim.replay import replay
from sim.vehicle import load_vehicle, save_vehicle
from sysid.fit import PARAMETERS, FitConfig, fit

DOC = """Fit vehicle parameters to flight logs by output error (thesis §5.2.2-5.3, done better).

The model is flown with the logged motor commands (each held until the next row) and
the squared difference to the measured pose is minimised. Multiple shooting: the
airborne part of each log (above --min-altitude) is cut into windows of --window
seconds, each started from the measured pose with its own start corrections,
velocities and rates as unknowns, so an unstable vehicle never flies open loop for
long. Shorter windows are fitted first (0.5, 1, 2 s), each stage starting from the last.
Levenberg-Marquardt with a robust (soft-L1) loss; positive parameters in log space,
within a factor --bound of their start.

Reported: each estimate with its standard error (from the Jacobian), the iterations,
the wall-clock time, the cost before and after, and the pose RMSE before and after. A
parameter the data cannot determine (relative standard error above 25 %, or correlated
above 0.98 with another, e.g. mass and thrust_coeff in vertical flight) is reported as
not identifiable and keeps its start value in FITTED.yaml.

Free parameters: {params}, or any parameter of an effect the start vehicle carries,
as effect.param (e.g. motor_lag.tau_s, drag.d_xy).

Writes FITTED.yaml (the start vehicle with the estimates), FITTED.json (the report) and,
with --plots DIR, measured / before / after plots of x, y, z and the attitude, the models
replayed with re-starts every --window seconds.

example:
  quad sysid fit flight.csv --vehicle start.yaml --free ixx,iyy --out fitted.yaml --plots fit_plots
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = FitConfig()
    parser.add_argument("logs", nargs="+", metavar="LOG.csv", help="flight logs (SPEC §10) of one vehicle")
    parser.add_argument("--vehicle", required=True, metavar="START.yaml", help="the model to start from")
    parser.add_argument("--free", required=True, metavar="P1,P2,...",
                        help="comma-separated parameters to fit, e.g. ixx,iyy")
    parser.add_argument("--out", required=True, metavar="FITTED.yaml", help="fitted vehicle to write")
    parser.add_argument("--plots", metavar="DIR", help="write measured/before/after plots here")
    parser.add_argument("--window", type=float, default=defaults.window_s, metavar="S",
                        help=f"shooting window length in seconds (default: {defaults.window_s})")
    parser.add_argument("--min-altitude", type=float, default=defaults.min_altitude_m, metavar="M",
                        help="ignore samples below this altitude: on or near the floor "
                             f"(default: {defaults.min_altitude_m})")
    parser.add_argument("--bound", type=float, default=defaults.bound_factor, metavar="F",
                        help="keep positive parameters within start/F..start·F "
                             f"(default: {defaults.bound_factor:g})")


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.window) and args.window > 0 and math.isfinite(args.bound) and args.bound > 1):
        raise ValueError(f"--window must be positive and --bound above 1 (got {args.window}, {args.bound})")
    out = Path(args.out)
    check_not_overwriting([out, out.with_suffix(".json")],                 # the vehicle and its report
                          [p for log in args.logs for p in (Path(log), sidecar_path(log))])
    vehicle = load_vehicle(args.vehicle)
    logs = [read_log(path) for path in args.logs]
    free = [name.strip() for name in args.free.split(",") if name.strip()]
    config = replace(FitConfig(), window_s=args.window, min_altitude_m=args.min_altitude,
                     bound_factor=args.bound)
    result = fit(logs, vehicle, free, config)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_vehicle(result.vehicle, out)
    report = result.report() | {"logs": [str(p) for p in args.logs], "start_vehicle": vehicle.source,
                                "fitted_vehicle": str(out)}
    out.with_suffix(".json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"{len(logs)} log(s), {result.windows} windows of {config.window_s:g} s, {result.samples} poses; "
          f"{result.iterations} iterations, {result.evaluations} model evaluations, {result.wall_s:.1f} s")
    print(f"{'parameter':<22}{'start':>14}{'estimate':>14}{'std error':>12}  note")
    for p in result.parameters:
        print(f"{p.name:<22}{p.start:>14.6g}{p.estimate:>14.6g}{p.standard_error:>12.3g}  "
              f"{p.note or 'identified (' + format(p.standard_error / abs(p.estimate), '.2%') + ')'}")
    before, after = result.rmse_before, result.rmse_after
    print(f"cost {result.cost_before:.4g} -> {result.cost_after:.4g}; pose RMSE "
          f"{before['pos_rmse_m']:.4g} m, {before['att_rmse_rad']:.4g} rad -> "
          f"{after['pos_rmse_m']:.4g} m, {after['att_rmse_rad']:.4g} rad")
    print(f"fitted vehicle written to {out}, report to {out.with_suffix('.json')}")
    if args.plots:
        from sim.plots import plot_fit
        start_model, fitted_model = Model.from_vehicle(vehicle), Model.from_vehicle(result.vehicle)
        for log in logs:
            before_run = replay(start_model, log, horizon_s=config.window_s)
            after_run = replay(fitted_model, log, horizon_s=config.window_s)
            for path in plot_fit(log, before_run, after_run, Path(args.plots)):
                print(f"plot written to {path}")
    return 0


__all__ = ["DOC", "PARAMETERS", "add_arguments", "run"]
