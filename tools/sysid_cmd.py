"""System identification (thesis ch. 5, SPEC §12): the vehicle's parameters from measurements.

`quad sysid SUBCOMMAND --help` explains each subcommand and its options.

example:
  quad sysid make-testbench --vehicle sim/vehicles/thesis.yaml --out bench.csv --seed 1
  quad sysid testbench bench.csv --out bench_fit
  quad sysid inertia sysid/components/thesis.yaml --json inertia.json
  quad sysid fit flight.csv --vehicle start.yaml --free ixx,iyy --out fitted.yaml
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from schema import ConfigError, to_plain
from sim.vehicle import RadSActuator, load_vehicle
from sysid import inertia as inertia_model
from sysid import testbench as tb
from sysid.synthetic import BenchConfig, make_testbench
from tools import sysid_fit_cmd


@dataclass(frozen=True)
class Subcommand:
    """One `quad sysid` subcommand: its help text (first line = summary; include an
    "example:"), the function adding its arguments to a parser, and the one running it."""

    doc: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


# --- testbench -------------------------------------------------------------------------------

TESTBENCH_DOC = """Fit ct, cτ and the PWM→Ω map to a motor testbench run (thesis §5.2.1, eq. 5.1-5.7).

Reads a SPEC §12 testbench CSV (columns t [s], pwm_us, omega_rad_s, thrust_n, torque_nm;
PWM steps, e.g. 1100…2000 µs, 1 s each, 50 Hz). A step edge is where pwm_us changes.
The samples after each edge, while the rotor speed is still settling, are dropped: by
default the step has settled at the first of 3 consecutive samples within max(3 σ, 1 %
of the step) of the step's level (the median of its last third; σ from the median
absolute deviation there); --settle-s S drops a fixed S seconds after each edge instead.
ct = F/Ω² and cτ = τ/Ω² are fitted by linear least squares through the origin over the
settled samples, with heteroscedasticity-consistent standard errors and the centred R²,
and checked against an affine fit (its intercept should be within ~3 standard errors of
zero). The PWM→Ω map is each level's mean settled speed, made increasing.

Writes DIR/actuator.yaml (the vehicle.yaml actuator block, kind rad_s, with min/max the
measured speed range and the fit statistics as comments), DIR/motor_calibration.yaml
(for the PWM/DShot drivers), DIR/report.json and the plots DIR/thrust_vs_omega2.png,
DIR/torque_vs_omega2.png, DIR/pwm_vs_omega.png. If BENCH.json beside the CSV is the
truth sidecar of `quad sysid make-testbench`, the errors against it are reported too.

example:
  quad sysid testbench bench.csv --out bench_fit
  quad sysid testbench bench.csv --out bench_fit --settle-s 0.3
"""


def add_testbench_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bench", metavar="BENCH.csv", help="testbench CSV (SPEC §12)")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for the results (created)")
    parser.add_argument("--settle-s", type=float, metavar="S",
                        help="drop a fixed S seconds after each step edge instead of detecting the "
                             "settling from the rotor speed (default: detect)")
    parser.add_argument("--no-plots", action="store_true", help="skip the three PNG figures")


def _truth_sidecar(bench_path: Path) -> dict | None:
    sidecar = bench_path.with_suffix(".json")
    try:
        data = json.loads(sidecar.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("kind") == "synthetic_testbench" else None


def _truth_errors(fit: tb.TestbenchFit, truth: dict) -> dict:
    command = np.asarray(truth["pwm_map"]["command"], dtype=float)
    omega = np.asarray(truth["pwm_map"]["omega_rad_s"], dtype=float)
    fitted = fit.pwm_map.omega(command)
    return {"thrust_coeff": truth["thrust_coeff"], "torque_coeff": truth["torque_coeff"],
            "thrust_coeff_error": fit.thrust.estimate / truth["thrust_coeff"] - 1,
            "torque_coeff_error": fit.torque.estimate / truth["torque_coeff"] - 1,
            "pwm_map_max_abs_error_rad_s": float(np.max(np.abs(fitted - omega))),
            "source": "sidecar of quad sysid make-testbench"}


def print_testbench(fit: tb.TestbenchFit, report: dict) -> None:
    samples = report["samples"]
    steps = [s for s in fit.steps if s.used]
    levels = sorted({s.pwm_us for s in fit.steps})
    how = ("settling detected from Ω" if fit.settling == "auto"
           else f"a fixed {fit.settle_s:g} s dropped after each edge")
    settle = [s.settle_s for s in steps]
    print(f"{fit.bench.source}: {samples['total']} samples at {1 / samples['period_s']:.0f} Hz, "
          f"{len(fit.steps)} PWM steps {levels[0]:g}…{levels[-1]:g} µs; {how} "
          f"({min(settle):.2f}–{max(settle):.2f} s after the edges): "
          f"{samples['used']} samples used, {samples['discarded']} discarded")
    print(f"{'pwm_us':>7} {'used/all':>9} {'settle [s]':>10} {'Ω [rad/s]':>10} {'σΩ':>6} "
          f"{'thrust [N]':>10} {'torque [N m]':>12}")
    for s in fit.steps:
        shown = f"{s.settle_s:10.2f}" if s.used else f"{'left out':>10}"
        print(f"{s.pwm_us:7g} {f'{s.n_settled if s.used else 0}/{s.stop - s.start}':>9} {shown} "
              f"{s.omega_mean:10.1f} {s.omega_std:6.2f} {s.thrust_mean:10.4f} {s.torque_mean:12.6f}")
    print(f"{'coefficient':<18} {'estimate':>12} {'std. error':>10} {'rel.':>7} {'R²':>8} "
          f"{'rmse':>10}   affine check: intercept (t)")
    for label, f, unit in (("ct [N/(rad/s)²]", fit.thrust, "N"), ("cτ [N m/(rad/s)²]", fit.torque, "N m")):
        print(f"{label:<18} {f.estimate:12.5e} {f.standard_error:10.2e} {f.relative_standard_error:7.2%} "
              f"{f.r_squared:8.5f} {f.rmse:6.3g} {unit:<3}   {f.intercept:+.3g} {unit} "
              f"(t = {f.intercept_t:+.1f})")
    lo, hi = fit.omega_range
    print(f"rotor speed range {lo:.1f} … {hi:.1f} rad/s (actuator min/max); PWM→Ω map at "
          f"{len(fit.pwm_map.command)} levels")
    truth = report.get("truth")
    if truth:
        print(f"against the truth in the sidecar: ct {truth['thrust_coeff_error']:+.3%}, "
              f"cτ {truth['torque_coeff_error']:+.3%}, PWM→Ω at most "
              f"{truth['pwm_map_max_abs_error_rad_s']:.2f} rad/s off")
    for w in fit.warnings:
        print(f"warning: {w}")


def run_testbench(args: argparse.Namespace) -> int:
    bench_path = Path(args.bench)
    bench = tb.read_testbench(bench_path)
    fit = tb.fit_testbench(bench, settle_s=args.settle_s)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    source = f"quad sysid testbench {args.bench}"
    report = fit.report()
    truth = _truth_sidecar(bench_path)
    if truth:
        report["truth"] = _truth_errors(fit, truth)
    written = [out / "actuator.yaml", out / "motor_calibration.yaml", out / "report.json"]
    written[0].write_text(tb.actuator_yaml(fit, source))
    written[1].write_text(tb.motor_calibration_yaml(fit.pwm_map, source))
    written[2].write_text(json.dumps(to_plain(report), indent=2) + "\n")
    if not args.no_plots:
        from sysid import plots
        name = bench_path.name
        written.append(plots.plot_thrust(fit, out / "thrust_vs_omega2.png", f"{name}: thrust vs Ω²"))
        written.append(plots.plot_torque(fit, out / "torque_vs_omega2.png", f"{name}: torque vs Ω²"))
        written.append(plots.plot_pwm_map(fit, out / "pwm_vs_omega.png", f"{name}: PWM vs rotor speed"))
    print_testbench(fit, report)
    print("written: " + ", ".join(str(p) for p in written))
    return 0




# --- make-testbench --------------------------------------------------------------------------

MAKE_TESTBENCH_DOC = """Write a synthetic motor testbench CSV with a known truth, to check the fit against.

The vehicle's rad_s actuator gives the true ct, cτ and the speed range. The run: PWM
steps 1100, 1200, …, 2000 µs, 1 s each, 50 Hz, the motor starting at rest; the ESC's
settled speed Ω_ss(p) = min + (max − min)(u + κ u (1 − u)), u = (p − 1100)/900 (slightly
concave, κ = --curvature); a first-order motor (--tau-s); thrust ct Ω² and torque cτ Ω²
through a first-order load cell (--loadcell-tau-s); a tachometer that reports the mean
speed over the last sample period; Gaussian noise on all three. The truth goes to the
sidecar BENCH.json beside the CSV, which `quad sysid testbench` compares with.

example:
  quad sysid make-testbench --vehicle sim/vehicles/thesis.yaml --out bench.csv --seed 1
  quad sysid make-testbench --vehicle sim/vehicles/thesis.yaml --out quiet.csv \\
      --noise-thrust-n 0 --noise-torque-nm 0 --noise-omega-rad-s 0
"""


def add_make_testbench_arguments(parser: argparse.ArgumentParser) -> None:
    d = BenchConfig()
    parser.add_argument("--vehicle", required=True, metavar="V.yaml",
                        help="vehicle file with a rad_s actuator (SPEC §3): the true ct, cτ, min, max")
    parser.add_argument("--out", required=True, metavar="BENCH.csv",
                        help="testbench CSV to write; the truth sidecar BENCH.json goes beside it")
    parser.add_argument("--noise-thrust-n", type=float, default=d.noise_thrust_n, metavar="N",
                        help=f"thrust noise σ [N] (default: {d.noise_thrust_n:g})")
    parser.add_argument("--noise-torque-nm", type=float, default=d.noise_torque_nm, metavar="NM",
                        help=f"torque noise σ [N m] (default: {d.noise_torque_nm:g})")
    parser.add_argument("--noise-omega-rad-s", type=float, default=d.noise_omega_rad_s, metavar="W",
                        help=f"rotor speed noise σ [rad/s] (default: {d.noise_omega_rad_s:g})")
    parser.add_argument("--tau-s", type=float, default=d.tau_s, metavar="S",
                        help=f"motor time constant [s] (default: {d.tau_s:g})")
    parser.add_argument("--loadcell-tau-s", type=float, default=d.loadcell_tau_s, metavar="S",
                        help=f"load cell filter time constant [s], 0 for none "
                             f"(default: {d.loadcell_tau_s:g})")
    parser.add_argument("--curvature", type=float, default=d.curvature, metavar="K",
                        help=f"κ of the PWM→Ω curve, 0 ≤ κ < 1, 0 is affine (default: {d.curvature:g})")
    parser.add_argument("--seed", type=int, default=d.seed, help=f"noise seed (default: {d.seed})")


def run_make_testbench(args: argparse.Namespace) -> int:
    vehicle = load_vehicle(args.vehicle)
    if not isinstance(vehicle.actuator, RadSActuator):
        raise ConfigError(vehicle.source, "actuator.kind", vehicle.actuator.kind,
                          "make-testbench needs a rad_s actuator (its true ct and cτ)")
    config = BenchConfig(noise_thrust_n=args.noise_thrust_n, noise_torque_nm=args.noise_torque_nm,
                         noise_omega_rad_s=args.noise_omega_rad_s, tau_s=args.tau_s,
                         loadcell_tau_s=args.loadcell_tau_s, curvature=args.curvature, seed=args.seed)
    if Path(args.out).suffix.lower() == ".json":
        raise ValueError(f"--out {args.out}: the truth goes to the .json beside the CSV; name the CSV .csv")
    synthetic = make_testbench(vehicle.actuator, config, source=args.out)
    path = tb.write_testbench(synthetic.bench, args.out)
    truth = synthetic.truth() | {"vehicle": vehicle.name, "vehicle_source": vehicle.source}
    sidecar = path.with_suffix(".json")
    sidecar.write_text(json.dumps(truth, indent=2) + "\n")
    b = synthetic.bench
    print(f"{path}: {len(b)} samples, {len(synthetic.pwm_us)} PWM steps {synthetic.pwm_us[0]:g}…"
          f"{synthetic.pwm_us[-1]:g} µs at {config.rate_hz:g} Hz from {vehicle.name}; truth in {sidecar}")
    print(f"truth: ct {synthetic.thrust_coeff:.5e} N/(rad/s)², cτ {synthetic.torque_coeff:.5e} N m/(rad/s)², "
          f"Ω {synthetic.omega_rad_s[0]:.1f} … {synthetic.omega_rad_s[-1]:.1f} rad/s; noise σ "
          f"{config.noise_thrust_n:g} N, {config.noise_torque_nm:g} N m, {config.noise_omega_rad_s:g} rad/s; "
          f"τ motor {config.tau_s:g} s, load cell {config.loadcell_tau_s:g} s")
    return 0


# --- inertia ---------------------------------------------------------------------------------

INERTIA_DOC = """The diagonal inertia of a component model (thesis §5.2.1), with each component's share.

COMPONENTS.yaml lists bodies (cylinder, point, box, rod) with their mass, size and
position(s) in the body frame (FRD); the format is in sysid/inertia.py and docs/sysid.md.
Each body's own inertia (thesis eq. 5.8) is moved to the common centre of mass by the
parallel-axis theorem (eq. 5.9) and summed (eq. 5.10); the products of inertia are shown
as a check of the diagonal model. With reference_inertia_kgm2 in the file, the
difference to it is explained through Ixx + Iyy − Izz = 2 ∫ z² dm (perpendicular-axis
theorem). sysid/components/thesis.yaml holds the thesis' components (SPEC §3).

example:
  quad sysid inertia sysid/components/thesis.yaml
  quad sysid inertia my_quad.yaml --json inertia.json
"""


def add_inertia_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("components", metavar="COMPONENTS.yaml", help="component model file")
    parser.add_argument("--json", metavar="OUT", help="also write the result as JSON")


def print_inertia(result: inertia_model.InertiaResult) -> None:
    model = result.model
    com = result.centre_of_mass_m
    print(f"{model.name} ({model.source}): mass {result.mass_kg:.4g} kg, centre of mass "
          f"({com[0]:.4f}, {com[1]:.4f}, {com[2]:.4f}) m; inertia about it [kg m²]")
    print(f"{'component':<20} {'kind':<9} {'n':>2} {'mass [kg]':>9}  "
          + "  ".join(f"{axis:>9} {'share':>6}" for axis in ("Ixx", "Iyy", "Izz")))
    for c, part, share in zip(model.components, result.parts_kgm2, result.shares()):
        print(f"{c.name[:20]:<20} {c.kind:<9} {c.count:>2} {c.total_mass_kg:9.4f}  "
              + "  ".join(f"{part[i, i]:9.6f} {share[i]:6.1%}" for i in range(3)))
    diag = result.diagonal
    print(f"{'total':<20} {'':<9} {'':>2} {result.mass_kg:9.4f}  "
          + "  ".join(f"{diag[i]:9.6f} {'':>6}" for i in range(3)))
    t = result.tensor_kgm2
    print(f"products of inertia: xy {t[0, 1]:.3g}, xz {t[0, 2]:.3g}, yz {t[1, 2]:.3g} kg m² "
          f"(the vehicle model keeps the diagonal)")
    print(f"vehicle.yaml: inertia_kgm2: [{diag[0]:.6f}, {diag[1]:.6f}, {diag[2]:.6f}]")
    ref = model.reference_inertia_kgm2
    if ref is None:
        return
    diff = diag - np.array(ref)
    label = model.reference_source or "reference"
    print(f"{label}: [{ref[0]:.6f}, {ref[1]:.6f}, {ref[2]:.6f}]; this model differs by "
          + ", ".join(f"{n} {d:+.6f} ({d / r:+.2%})" for n, d, r in zip(("Ixx", "Iyy", "Izz"), diff, ref)))
    planar = result.out_of_plane()
    ref_planar = ref[0] + ref[1] - ref[2]
    if math.isclose(planar.sum(), ref_planar, rel_tol=1e-3, abs_tol=1e-9):
        return
    parts = ", ".join(f"{c.name} {d:.6f}" for c, d in zip(model.components, planar) if abs(d) > 1e-12)
    print(f"why Izz differs: Ixx + Iyy − Izz = 2 ∫ z² dm, the mass's spread out of the rotor plane, is "
          f"{planar.sum():.6f} kg m² here ({parts or 'nothing'}) but {ref_planar:.6f} in the {label} values. "
          f"A body in the plane z = 0 adds to Izz exactly what it adds to Ixx + Iyy "
          f"(perpendicular-axis theorem), so no placement of point masses in the plane that keeps "
          f"Ixx and Iyy reaches the {label} Izz: it needs {ref_planar - planar.sum():+.6f} kg m² of "
          f"2 ∫ z² dm that these components do not have.")


def run_inertia(args: argparse.Namespace) -> int:
    result = inertia_model.compute(inertia_model.load_components(args.components))
    print_inertia(result)
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
        print(f"written: {path}")
    return 0


# --- the table -------------------------------------------------------------------------------

SUBCOMMANDS: dict[str, Subcommand] = {
    "testbench": Subcommand(TESTBENCH_DOC, add_testbench_arguments, run_testbench),
    "make-testbench": Subcommand(MAKE_TESTBENCH_DOC, add_make_testbench_arguments, run_make_testbench),
    "inertia": Subcommand(INERTIA_DOC, add_inertia_arguments, run_inertia),
    "fit": Subcommand(sysid_fit_cmd.DOC.format(params=", ".join(sysid_fit_cmd.PARAMETERS)),
                      sysid_fit_cmd.add_arguments, sysid_fit_cmd.run),
}
"""`quad sysid NAME`: a new subcommand is one more entry here."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="sysid_command", metavar="SUBCOMMAND", required=True,
                                help="one of: " + ", ".join(SUBCOMMANDS))
    for name, command in SUBCOMMANDS.items():
        doc = command.doc.strip()
        cmd = sub.add_parser(name, help=doc.splitlines()[0], description=doc,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        command.add_arguments(cmd)


def run(args: argparse.Namespace) -> int:
    return SUBCOMMANDS[args.sysid_command].run(args)
