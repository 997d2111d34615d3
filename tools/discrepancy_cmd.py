"""Find what the simulation gets wrong on measured flights, name the cause, extend the model (SPEC §11).

The logged motor commands are replayed through the nominal vehicle and its residuals
measured: force and torque (accelerations from the measured pose, smoothed without phase
lag) and the pose error over short open-loop windows. Every effect of SPEC §5 (drag,
motor_lag, ground_effect, thrust_gain, motor_imbalance, com_offset, inertia,
external_force, battery_sag) is fitted as an extension of the nominal model — first by
regression on the force and torque residuals, then the promising ones by output error —
and scored on data not used to fit it: alternate blocks of --block seconds of one log,
or whole logs when several are given. The cause is the effect with the best penalised
held-out score whose gain passes --min-gain, else `none`; effects that explain the data
about as well are reported as confused with it. Further effects are added one at a time
(forward selection) while the next one improves the held-out prediction of the model with
the earlier ones significantly; then each named effect is tried replaced by pairs (or one) of
the others, and a replacement that predicts significantly better is taken (the swap step,
`swaps` in the report); all named effects are then refitted together. What they
leave is reported per axis (`unexplained`), beside a ridge regression on state and
commands that is not a physical cause. Samples below --floor-clearance rest on
the floor and are left out; lost frames are gaps, never interpolated. A --test flight is
kept out of all of that: only the nominal and the extended vehicle fly it, which measures
the written vehicle on data it has never seen (fit on four flights, test on the fifth).

Every argument is checked before any work: numbers, the vehicle, every log and --test log
(read and put on the analysis' grid), and --out (writable, not an input); progress goes to
stderr as timed lines with a bar per stage, the result to stdout.

Writes DIR/report.json (cause, params, gain = 1 - E_extended / E_nominal on held-out 1 s
windows, the nominal and extended pose RMSE, every candidate's params, gain and score,
every named cause in `causes`, `unexplained` and `unexplained_by_axis`), DIR/summary.md
(the same in words), DIR/vehicle_extended.yaml (the input vehicle with every named effect
under `effects:`, loadable as is) and DIR/unexplained.png, DIR/residuals_*.png (unless
--no-plots).

example:
  quad discrepancy flight.csv --vehicle sim/vehicles/thesis.yaml --out discrepancy_out
  quad discrepancy f1.csv f2.csv f3.csv --vehicle my_quad.yaml --out out --no-plots
  quad discrepancy f1.csv f2.csv f3.csv f4.csv --test f5.csv --vehicle my_quad.yaml --out fold5
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

from discrepancy.analysis import AnalysisConfig, analyse
from discrepancy.holdout import score_holdout
from discrepancy.progress import Progress
from discrepancy.report import check_out, write
from discrepancy.tracks import make_tracks
from flightview.page import check_out as check_page
from sim.dynamics import Model
from sim.flightlog import read_log, same_file, sidecar_path
from sim.vehicle import load_vehicle
from tools.view_cmd import add_skip_option, write_beside


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = AnalysisConfig()
    parser.add_argument("logs", nargs="+", metavar="LOG.csv", help="flight logs (SPEC §10) of one vehicle")
    parser.add_argument("--vehicle", required=True, metavar="VEHICLE.yaml", help="the nominal vehicle model")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for report.json, summary.md, "
                        "vehicle_extended.yaml and the plots")
    parser.add_argument("--test", action="append", default=[], metavar="LOG.csv",
                        help="a flight kept out of the fit and the choice of cause, on which only the "
                             "nominal and the extended vehicle are compared (report.json 'test'); "
                             "repeat for several")
    parser.add_argument("--no-plots", action="store_true", help="skip the residual plots (faster)")
    add_skip_option(parser, "DIR/flight.html of the logs")
    parser.add_argument("--block", type=float, default=defaults.block_s, metavar="S",
                        help=f"length of the held-out time blocks of one log (default: {defaults.block_s:g})")
    parser.add_argument("--min-gain", type=float, default=defaults.selection.min_gain, metavar="G",
                        help="smallest held-out gain that names a cause instead of 'none' "
                             f"(default: {defaults.selection.min_gain:g})")
    parser.add_argument("--floor-clearance", type=float, default=defaults.tracks.floor_clearance_m,
                        metavar="M", help="samples lower than this rest on the floor and are left out "
                                          f"(default: {defaults.tracks.floor_clearance_m:g})")
    parser.add_argument("--refine", type=int, default=defaults.refine, metavar="N",
                        help=f"effects refined by output error (default: {defaults.refine})")


def check_numbers(args: argparse.Namespace) -> None:
    """Every numeric option finite and in range, naming the first that is not."""
    for flag, value, ok, rule in (("--block", args.block, args.block > 0, "a positive number of seconds"),
                                  ("--min-gain", args.min_gain, 0 <= args.min_gain < 1, "in [0, 1)"),
                                  ("--floor-clearance", args.floor_clearance, args.floor_clearance >= 0,
                                   "a height in metres, not negative"),
                                  ("--refine", args.refine, args.refine >= 0, "not negative")):
        if not (math.isfinite(value) and ok):
            raise ValueError(f"{flag} {value}: must be {rule}")


def check_logs(logs: list[str], tests: list[str]) -> None:
    """No log given twice, and no log both fitted and tested."""
    given = [(p, "a log") for p in logs] + [(p, "a --test") for p in tests]
    for i, (a, kind_a) in enumerate(given):
        for b, kind_b in given[i + 1:]:
            if same_file(a, b):
                if kind_a != kind_b:
                    raise ValueError(f"{a}: is both fitted and tested (a log and a --test); "
                                     "a test flight must be a new one")
                raise ValueError(f"{a}: given twice as {kind_a}; each flight counts once")


def run(args: argparse.Namespace) -> int:
    check_numbers(args)
    check_logs(args.logs, args.test)
    inputs = [args.vehicle] + [q for p in args.logs + args.test for q in (p, sidecar_path(p))]
    check_out(args.out, inputs)
    if not args.no_view:
        check_page(Path(args.out) / "flight.html", args.logs + args.test)
    vehicle = load_vehicle(args.vehicle)
    logs = [read_log(path) for path in args.logs]
    tests = [read_log(path) for path in args.test]
    base = AnalysisConfig()
    config = dataclasses.replace(
        base, block_s=args.block, refine=args.refine,
        tracks=dataclasses.replace(base.tracks, floor_clearance_m=args.floor_clearance),
        selection=dataclasses.replace(base.selection, min_gain=args.min_gain))
    make_tracks(logs + tests, Model.from_vehicle(vehicle), config.tracks)   # units, rates, airborne time
    progress = Progress()
    analysis = analyse(logs, vehicle, config, progress=progress)
    if tests:
        progress(f"scoring the extended vehicle on the {len(tests)} test flight(s)")
        analysis.holdout = score_holdout(analysis, tests)
    paths = write(analysis, args.out)
    if not args.no_plots:
        from discrepancy.plots import plot
        progress("plots")
        paths.update({p.stem: p for p in plot(analysis, Path(args.out))})
    if not args.no_view:
        write_beside(Path(args.out) / "flight.html", args.logs + args.test,
                     f"discrepancy: {len(args.logs) + len(args.test)} flight(s)")
    if not analysis.causes:
        print("cause: none")
    for i, c in enumerate(analysis.causes):
        print(f"{'cause' if i == 0 else 'and'}: {c.effect} {c.params}, held-out gain {c.gain:.1%} "
              f"({c.gain_increment:+.1%})"
              + (f" — {', '.join(c.at_bound)} at the search bound: a proxy, not a measurement"
                 if c.proxy else "")
              + (f" (in place of {', '.join(c.replaced)})" if c.replaced else ""))
    if analysis.causes:
        print(f"unexplained: {1 - analysis.gain:.1%} of the nominal held-out error")
    if analysis.confused:
        print(f"confused with: {', '.join(analysis.confused)}")
    if analysis.holdout is not None:
        h = analysis.holdout
        print(f"test flights: gain {h.verdict.gain:.1%} (z {h.verdict.z:.1f}) on {h.windows.count} windows")
    print(f"{analysis.wall_s:.1f} s; wrote {', '.join(str(p) for p in paths.values())}")
    return 0
