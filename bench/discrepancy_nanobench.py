"""`quad discrepancy` on the five real NanoBench Crazyflie flights: fit on four, test on the fifth.

Imports the five flights of --data (`sim.importers.nanobench`, as `quad import-log
--format nanobench` does) into --out, then for each choice of held-out flight runs the
tool's analysis on the other four (which itself holds each of the four out in turn to
choose the cause) and scores the written vehicle on the fifth, which it never saw
(`discrepancy.holdout`, the command's `--test`). Also scores every candidate, fitted
on the four, on the fifth: whether the named cause is also the one that generalises.
With --all, the analysis of all five flights together (what a user would run) too.

Prints one row per fold (cause, parameters, confusions, the gain among the four, the
gain on the fifth) and the spread of the parameters over the folds; --json OUT writes
it all; each fold's report.json and summary.md are in --out/<fold>/, and --plots DIR
writes the study's figures (test gains, parameters per fold, the tool's residual plots
of the --all run). Runs for ~15 min on a 2-core machine.

example:
  python bench/discrepancy_nanobench.py --json nanobench.json --plots docs/img/nanobench --all
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import cpu_name
from _common import parser as bench_parser

from discrepancy.analysis import AnalysisConfig, analyse
from discrepancy.candidates import Candidate, Param
from discrepancy.holdout import score_holdout
from discrepancy.report import write
from discrepancy.residuals import kinematics
from discrepancy.selection import held_out, judge
from discrepancy.shooting import cut_windows, flight_blocks, fly, nuisance_scale
from discrepancy.tracks import make_tracks
from sim.dynamics import Model
from sim.flightlog import read_log
from sim.importers.nanobench import import_nanobench
from sim.vehicle import Vehicle, bundled_vehicle, load_vehicle
from sysid.fit import pose_errors

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data" / "nanobench"
AXES = ("north_m", "east_m", "down_m", "roll_rad", "pitch_rad", "yaw_rad")


def import_flights(data: Path, folder: Path, vehicle: Vehicle) -> dict[str, Path]:
    """Every NanoBench CSV of `data` as a SPEC §10 log in `folder`, by its short name (B2, …)."""
    sources = sorted(p for p in data.glob("B*.csv"))
    if not sources:
        raise SystemExit(f"{data}: no NanoBench flights (B*.csv) here; give --data")
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for src in sources:
        name = src.stem.split("_")[0]
        out[name] = import_nanobench(src, vehicle=vehicle).write(folder / f"{name}.csv")
    return out


PLACEBO_K = 1.0 + 1e-5
"""A thrust gain that changes nothing measurable (0.1 mm/s² at hover, 0.05 mm over a 1 s
window): its "gain" is the noise floor of the held-out score on real flights."""


def candidate_test_gains(vehicle: Vehicle, fold_report: dict, test_log) -> dict[str, float]:
    """Every candidate of a fold's report.json scored on its test flight, and the placebo (`PLACEBO_K`).

    A candidate's reported parameters are the mean of its inner folds' (the cause: refitted on
    all four); each flies as the vehicle with that effect, from its best start states.
    """
    config = AnalysisConfig()
    windows = flight_windows(vehicle, test_log, config)
    nominal = held_out(vehicle, None, None, windows, config.shooting)
    entries = [(c["effect"], c["params"]) for c in fold_report["candidates"]]
    gains = {}
    for effect, params in entries + [("placebo", {"k": PLACEBO_K})]:
        name = "thrust_gain" if effect == "placebo" else effect
        extended = dataclasses.replace(vehicle, effects=vehicle.effects.with_effect(name, **params))
        held = held_out(extended, None, None, windows, config.shooting, reference=nominal)
        verdict = judge(nominal, held, len(params))
        gains[effect] = verdict.gain
        if effect == "placebo":
            gains["placebo_z"] = verdict.z
    return gains


def flight_windows(vehicle: Vehicle, log, config: AnalysisConfig):
    """One flight's 1 s score windows, cut as the analysis cuts them."""
    tracks = make_tracks([log], Model.from_vehicle(vehicle), config.tracks)
    kins = [kinematics(t, config.smoothing) for t in tracks]
    return cut_windows(tracks, kins, flight_blocks(tracks, kins, config.block_s), config.score_window_s)


def axis_errors(nominal: Vehicle, extended: Vehicle, log, config: AnalysisConfig | None = None) -> dict:
    """RMS error per axis over `log`'s 1 s windows: position north/east/down [m], attitude roll/pitch/yaw
    [rad, components of the body-frame error rotation] — what the extended model fixes and what it leaves."""
    config = config or AnalysisConfig()
    windows = flight_windows(nominal, log, config)
    shooting = config.shooting
    reference = held_out(nominal, None, None, windows, shooting)
    out = {}
    for name, v in (("nominal", nominal), ("extended", extended)):
        held = reference if v is nominal else held_out(v, None, None, windows, shooting, reference=reference)
        pos, quat = fly(v, None, None, windows, held.nuisances * nuisance_scale(shooting))
        pos_err, att_err = pose_errors(windows, pos, quat)
        n = max(float(windows.mask.sum()), 1.0)
        rms = [math.sqrt(float((e[..., i] ** 2).sum()) / n) for e in (pos_err, att_err) for i in range(3)]
        out[name] = dict(zip(AXES, rms))
    return out


def fold(logs: dict[str, Path], test: str, vehicle: Vehicle, out: Path) -> None:
    """Fit on every flight but `test`, score the written vehicle on `test`: out/without_<test>/."""
    clock = time.perf_counter()
    train = [read_log(path) for name, path in logs.items() if name != test]
    analysis = analyse(train, vehicle, progress=lambda message: print(f"  [{test}] {message}", flush=True))
    analysis.holdout = score_holdout(analysis, [read_log(logs[test])])
    write(analysis, out / f"without_{test}")
    h = analysis.holdout
    print(f"fold without {test}: {analysis.cause} {analysis.winner.params if analysis.winner else {}}, "
          f"gain on {test} {h.verdict.gain:.3f} ({time.perf_counter() - clock:.0f} s)", flush=True)


def fold_row(folder: Path, test: str, vehicle: Vehicle) -> dict:
    """A fold's report.json with its test flight's scores of every candidate and per axis."""
    row = json.loads((folder / f"without_{test}" / "report.json").read_text())
    test_log = read_log(folder / "logs" / f"{test}.csv")
    extended = load_vehicle(folder / f"without_{test}" / "vehicle_extended.yaml")
    row["fold"] = test
    row["candidate_test_gains"] = candidate_test_gains(vehicle, row, test_log)
    row["test_axes"] = axis_errors(vehicle, extended, test_log)
    return row


def all_flights(logs: dict[str, Path], vehicle: Vehicle, out: Path) -> None:
    """The analysis of all flights together (held-out flights only inside it), with its plots."""
    from discrepancy.plots import plot

    analysis = analyse([read_log(p) for p in logs.values()], vehicle,
                       progress=lambda message: print(f"  [all] {message}", flush=True))
    write(analysis, out / "all")
    plot(analysis, out / "all")


ALL_PLOTS = ("residuals_inertia", "residuals_motor_imbalance", "residuals_com_offset")


def _params_text(params: dict) -> str:
    return ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in params.items())


def spread(rows: list[dict]) -> dict[str, dict]:
    """Per named cause: how many folds named it, and its parameters' mean, min, max over them."""
    out: dict[str, dict] = {}
    for row in rows:
        entry = out.setdefault(row["cause"], {"folds": [], "params": {}})
        entry["folds"].append(row["fold"])
        for k, v in row["params"].items():
            entry["params"].setdefault(k, []).append(v)
    for entry in out.values():
        entry["params"] = {k: {"mean": statistics.fmean(v), "min": min(v), "max": max(v),
                               "rel_spread": (max(v) - min(v)) / abs(statistics.fmean(v))
                               if statistics.fmean(v) else math.nan}
                           for k, v in entry["params"].items() if isinstance(v[0], float)}
    return out


def print_table(rows: list[dict], vehicle: Vehicle) -> None:
    print(f"{'test':<5}{'cause':<17}{'gain 4':>8}{'gain 5th':>9}{'z 5th':>7}  {'pos/att 5th nominal':>20}"
          f"  {'extended':>14}  params; confused")
    for r in rows:
        t = r["test"]
        nom, ext = t["nominal"], t["extended"]
        z = t["consistency_z"] or 0.0
        print(f"{r['fold']:<5}{r['cause']:<17}{r['gain']:>8.3f}{t['gain']:>9.3f}{z:>7.1f}"
              f"  {nom['pos_rmse_m'] * 1e3:>7.1f} mm {math.degrees(nom['att_rmse_rad']):>6.1f}°"
              f"  {ext['pos_rmse_m'] * 1e3:>5.1f} mm {math.degrees(ext['att_rmse_rad']):>5.1f}°"
              f"  {_params_text(r['params'])}; {', '.join(r['confused_with']) or '-'}")
    print("\ncandidates fitted on four, gain on the fifth:")
    labels = list(rows[0]["candidate_test_gains"])
    print(f"{'test':<5}" + "".join(f"{lab[:14]:>15}" for lab in labels))
    for r in rows:
        gains = r["candidate_test_gains"]
        print(f"{r['fold']:<5}" + "".join(f"{gains.get(lab, math.nan):>15.3f}" for lab in labels))
    print()
    print_axes(rows)
    print("\nparameters of the named cause over the folds (nominal inertia "
          f"{', '.join(f'{v:.4g}' for v in vehicle.inertia_kgm2)}):")
    for cause, entry in spread(rows).items():
        print(f"  {cause}: folds {', '.join(entry['folds'])}")
        for k, s in entry["params"].items():
            print(f"    {k:<8} mean {s['mean']:.4g}  min {s['min']:.4g}  max {s['max']:.4g}  "
                  f"(max - min) / mean {s['rel_spread']:.2f}")


def print_axes(rows: list[dict]) -> None:
    print("RMS error per axis on the held-out flight, nominal -> extended (mm, degrees):")
    print(f"{'test':<5}" + "".join(f"{a.split('_')[0]:>16}" for a in AXES))
    for r in rows:
        cells = []
        for key in AXES:
            unit = 1e3 if key.endswith("_m") else math.degrees(1.0)
            cells.append(f"{r['test_axes']['nominal'][key] * unit:>8.1f}->"
                         f"{r['test_axes']['extended'][key] * unit:<6.1f}")
        print(f"{r['fold']:<5}" + "".join(cells))


def plot_folds(rows: list[dict], vehicle: Vehicle, folder: Path) -> list[Path]:
    """Two figures: the gains per fold (and per candidate), and the cause's parameters per fold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    names = [r["fold"] for r in rows]
    labels = [k for k in rows[0]["candidate_test_gains"] if k != "placebo_z"]
    fig, ax = plt.subplots(figsize=(9, 3.6))
    width = 0.8 / len(labels)
    for j, lab in enumerate(labels):
        ax.bar(np.arange(len(rows)) + (j - len(labels) / 2 + 0.5) * width,
               [r["candidate_test_gains"].get(lab, np.nan) for r in rows], width, label=lab)
    ax.plot(np.arange(len(rows)), [r["test"]["gain"] for r in rows], "k*", ms=11, label="named cause")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xticks(np.arange(len(rows)), [f"test {n}\n({r['cause']})" for n, r in zip(names, rows)])
    ax.set_ylabel("gain on the held-out flight")
    ax.legend(fontsize=7, ncol=4, loc="best")
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title("Fit on four flights, 1 s open-loop prediction of the fifth")
    fig.tight_layout()
    paths = [folder / "fold_gains.png"]
    fig.savefig(paths[0], dpi=80)
    plt.close(fig)

    nominal_inertia = dict(zip(("ixx", "iyy", "izz"), vehicle.inertia_kgm2))
    params = sorted({k for r in rows for k, v in r["params"].items() if isinstance(v, float)})
    if params:
        fig, ax = plt.subplots(figsize=(6, 3.4))
        for k in params:
            scale = nominal_inertia.get(k, 1.0)
            ax.plot(names, [r["params"].get(k, np.nan) / scale for r in rows], "o-",
                    label=k + (" / nominal" if k in nominal_inertia else ""))
        ax.set_xlabel("held-out flight")
        ax.set_ylabel("fitted on the other four")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("Parameters of the named cause per fold")
        fig.tight_layout()
        paths.append(folder / "fold_params.png")
        fig.savefig(paths[-1], dpi=80)
        plt.close(fig)
    return paths


PROFILE_FACTORS = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 20.0, 50.0)


def inertia_profile(vehicle: Vehicle, logs: dict[str, Path], plots: Path | None) -> dict:
    """Held-out gain of the nominal vehicle with Ixx and Iyy multiplied by each of PROFILE_FACTORS
    (Izz kept), per flight: where the optimum lies, also beyond the candidate's bound of 5x."""
    config = AnalysisConfig()
    inertia = Candidate("inertia", (Param("ixx", 0, 0, 1, 1), Param("iyy", 0, 0, 1, 1)))
    ixx, iyy, _ = vehicle.inertia_kgm2
    out = {}
    for name, path in logs.items():
        windows = flight_windows(vehicle, read_log(path), config)
        nominal = held_out(vehicle, None, None, windows, config.shooting)
        gains = []
        for f in PROFILE_FACTORS:
            theta = np.tile([f * ixx, f * iyy], (2, 1))
            held = held_out(vehicle, inertia, theta, windows, config.shooting, reference=nominal)
            gains.append(judge(nominal, held, 2).gain)
        out[name] = gains
        print(f"{name}: " + ", ".join(f"{f:g}x {g:.3f}" for f, g in zip(PROFILE_FACTORS, gains)), flush=True)
    if plots is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.4))
        for name, gains in out.items():
            ax.semilogx(PROFILE_FACTORS, gains, "o-", label=name)
        ax.axvline(5.0, color="k", ls="--", lw=0.8)
        ax.text(5.0, ax.get_ylim()[0], " candidate bound", fontsize=8, va="bottom")
        ax.set_xlabel("Ixx, Iyy / nominal (Izz nominal)")
        ax.set_ylabel("1 s held-out gain over nominal")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("Roll/pitch inertia profile, each flight on its own")
        fig.tight_layout()
        plots.mkdir(parents=True, exist_ok=True)
        fig.savefig(plots / "inertia_profile.png", dpi=80)
        plt.close(fig)
    return {"factors": list(PROFILE_FACTORS), "gains": out}


def main() -> None:
    parser = bench_parser(__doc__)
    parser.add_argument("--data", type=Path, default=DATA, help=f"the NanoBench folder (default: {DATA})")
    parser.add_argument("--vehicle", default=str(bundled_vehicle("crazyflie21")),
                        help="nominal vehicle (default: the bundled crazyflie21.yaml)")
    parser.add_argument("--out", type=Path, help="keep the imported logs and each fold's files here "
                                                "(default: a temporary folder)")
    parser.add_argument("--folds", nargs="+", metavar="NAME", help="held-out flights to run (default: all)")
    parser.add_argument("--all", action="store_true", help="also analyse all flights together")
    parser.add_argument("--plots", type=Path, metavar="DIR", help="write the study's figures here")
    parser.add_argument("--rescore", type=Path, metavar="DIR",
                        help="no fitting: score the test flights of an earlier run's --out DIR again")
    parser.add_argument("--profile", action="store_true",
                        help="only the held-out gain of the nominal vehicle with Ixx, Iyy times 1..50, "
                             "per flight (no fit)")
    args = parser.parse_args()
    vehicle = load_vehicle(args.vehicle)
    if args.profile:
        with tempfile.TemporaryDirectory() as tmp:
            profile = inertia_profile(vehicle, import_flights(args.data, Path(tmp), vehicle), args.plots)
        if args.json:
            Path(args.json).write_text(json.dumps(profile, indent=2) + "\n")
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = args.rescore or args.out or Path(tmp)
        if args.rescore is None:
            logs = import_flights(args.data, out / "logs", vehicle)
            for name in args.folds or list(logs):
                if name not in logs:
                    raise SystemExit(f"--folds: no flight {name!r} in {args.data} (have {', '.join(logs)})")
                fold(logs, name, vehicle, out)
            if args.all:
                all_flights(logs, vehicle, out)
        names = sorted(p.name.removeprefix("without_") for p in out.glob("without_*"))
        rows = [fold_row(out, name, vehicle) for name in names if not args.folds or name in args.folds]
        together = json.loads((out / "all" / "report.json").read_text()) if (out / "all").exists() else None
        if args.plots is not None:
            plot_folds(rows, vehicle, args.plots)
            for stem in ALL_PLOTS:
                if (out / "all" / f"{stem}.png").exists():
                    shutil.copy(out / "all" / f"{stem}.png", args.plots / f"all_{stem}.png")
    print(f"\nquad discrepancy on the NanoBench flights ({', '.join(names)}), {vehicle.source}, "
          f"on {cpu_name()}")
    print_table(rows, vehicle)
    if together is not None:
        print(f"\nall flights together: {together['cause']} {together['params']}, "
              f"gain {together['gain']:.3f}, confused with {together['confused_with'] or '-'}")
    if args.json:
        Path(args.json).write_text(json.dumps({"folds": rows, "spread": spread(rows), "all": together,
                                               "cpu": cpu_name()}, indent=2) + "\n")


if __name__ == "__main__":
    main()
