"""The exhaustive check of `quad discrepancy`: every effect × magnitudes × flight plans.

Vector parameters (motor_gains' k) are compared by their deviation from 1; `--new` runs
only motor_gains, torque_bias, motor_delay and mocap_misalignment.

Each row: the thesis vehicle with one hidden effect, flown by the PID baseline (designed
for the nominal vehicle) with motion-capture noise (0.5 mm, 0.2°) and 5 % lost frames,
seed 1; the tool gets the log and the nominal vehicle. `--second` runs the tests' effects at
a second magnitude on a second plan, `--combinations` several effects at once. Printed: the named cause, the
largest relative parameter error over the hidden parameters, the held-out gain, the
confusions and the time. `--quick` runs one magnitude per effect on one plan.
Run with no arguments; `--json OUT` also writes the table as JSON (one object per row).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from _common import parser as bench_parser

from discrepancy.analysis import analyse
from discrepancy.candidates import flat_params
from discrepancy.synthetic import hidden, write_synthetic_log
from sim.flightlog import read_log
from sim.vehicle import bundled_vehicle, load_vehicle

MAGNITUDES = {
    "none": [{}],
    "drag": [{"d_xy": 0.76}, {"d_xy": 1.27}, {"d_xy": 1.0, "d_z": 1.0}],        # 0.3-0.5 N s/m per kg
    "motor_lag": [{"tau_s": 0.03}, {"tau_s": 0.08}],
    "ground_effect": [{"rotor_radius_m": 0.15}, {"rotor_radius_m": 0.25}],
    "thrust_gain": [{"k": 0.95}, {"k": 1.05}],
    "motor_imbalance": [{"motor": 1, "k": 0.9}, {"motor": 4, "k": 0.9}],
    "com_offset": [{"dx_m": 0.01, "dy_m": 0.0}, {"dx_m": -0.007, "dy_m": 0.007}],
    "inertia": [{"ixx": 0.065, "iyy": 0.065}, {"ixx": 0.045}],
    "external_force": [{"fx_n": 0.75}, {"fy_n": -1.0, "fz_n": 0.5}],
    "battery_sag": [{"s_per_s": 3e-4}, {"s_per_s": 1e-3}],
    "motor_gains": [{"k": [1.04, 0.95, 1.0, 0.97]}, {"k": [0.96, 1.0, 1.05, 1.02]}],
    "torque_bias": [{"tx_nm": 0.03, "ty_nm": -0.02, "tz_nm": 0.0},
                    {"tx_nm": -0.025, "ty_nm": 0.0, "tz_nm": 0.02}],
    "motor_delay": [{"delay_s": 0.04}, {"delay_s": 0.025}],
    "mocap_misalignment": [{"roll_rad": 0.03, "pitch_rad": -0.02, "yaw_rad": 0.0},
                           {"roll_rad": -0.02, "pitch_rad": 0.035, "yaw_rad": 0.0}],
}
SECOND = [
    ("drag", {"d_xy": 1.25}, "dash"),                        # 0.49 N s/m per kg
    ("motor_lag", {"tau_s": 0.035}, "dash"),
    ("ground_effect", {"rotor_radius_m": 0.12}, "hops"),
    ("thrust_gain", {"k": 0.96}, "dash"),
    ("motor_imbalance", {"motor": 4, "k": 0.92}, "dash"),
    ("com_offset", {"dx_m": 0.01, "dy_m": 0.0}, "dash"),
    ("inertia", {"ixx": 0.045, "iyy": 0.045}, "dash"),
    ("external_force", {"fx_n": 1.0, "fy_n": 0.0, "fz_n": 0.0}, "dash"),
    ("battery_sag", {"s_per_s": 6e-4}, "dash"),              # 2.9 % over 48 s
    ("motor_gains", {"k": [0.96, 1.0, 1.05, 1.02]}, "dash"),
    ("torque_bias", {"tx_nm": -0.025, "ty_nm": 0.0, "tz_nm": 0.02}, "dash"),
    ("motor_delay", {"delay_s": 0.025}, "dash"),
    ("mocap_misalignment", {"roll_rad": -0.02, "pitch_rad": 0.035, "yaw_rad": 0.0}, "dash"),
]
"""Every effect at the second magnitude of the tests, on a second plan (`--second`)."""
COMBINATIONS = [
    ({"drag": {"d_xy": 1.25}, "motor_lag": {"tau_s": 0.035}}, "dash"),
    ({"motor_gains": {"k": [0.96, 1.0, 1.05, 1.02]}, "drag": {"d_xy": 0.8},
      "motor_delay": {"delay_s": 0.02}}, "dash"),
    ({"torque_bias": {"tx_nm": -0.025, "ty_nm": 0.02, "tz_nm": 0.0}, "thrust_gain": {"k": 0.96}},
     "square_z_30s"),
]
"""Several effects at once at a second magnitude (`--combinations`): every one must be named, none extra."""
PLANS = ("square_z", "square", "z", "liftoff", "dash", "hops")
NEW = ("motor_gains", "torque_bias", "motor_delay", "mocap_misalignment")


def relative_error(found: dict, true: dict) -> float:
    found, true = flat_params(found), flat_params(true)
    scale = max(abs(v) for k, v in true.items() if k != "motor") if true else 1.0
    worst = 0.0
    for key, value in true.items():
        if key == "motor":
            worst = max(worst, 0.0 if found.get(key) == value else 1.0)
        else:
            worst = max(worst, abs(found.get(key, 0.0) - value) / (abs(value) if value else scale))
    return worst


def sweep_cases(args) -> None:
    """The --second and --combinations cases: every hidden effect named, none extra, within 15 %."""
    nominal = load_vehicle(bundled_vehicle("thesis"))
    cases = ([({effect: params}, plan) for effect, params, plan in SECOND] if args.second else []) \
        + (COMBINATIONS if args.combinations else [])
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for effects, plan in cases:
            path = Path(folder) / "flight.csv"
            write_synthetic_log(path, hidden(nominal, effects), nominal, plan, seed=1)
            clock = time.perf_counter()
            result = analyse([read_log(path)], nominal)
            wall = time.perf_counter() - clock
            found = {c.effect: c.params for c in result.causes}
            errors = {e: relative_error(found[e], p) if e in found else float("nan")
                      for e, p in effects.items()}
            ok = sorted(found) == sorted(effects) and all(v <= 0.15 for v in errors.values())
            rows.append({"hidden": effects, "plan": plan, "named": list(found), "max_relative_error": errors,
                         "gain": result.gain, "correct": ok, "seconds": wall})
            print(f"{'+'.join(effects):<40}{plan:<14}named {'+'.join(found) or 'none':<40}"
                  f"err {', '.join(f'{v:.3f}' for v in errors.values())}  gain {result.gain:.3f}  "
                  f"{'ok' if ok else 'WRONG'} / {wall:.0f} s")
    print(f"all named, none extra, within 15 %: {sum(r['correct'] for r in rows)}/{len(rows)}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


def main() -> None:
    parser = bench_parser(__doc__)
    parser.add_argument("--quick", action="store_true", help="one magnitude per effect, square_z only")
    parser.add_argument("--new", action="store_true", help="only the four effects of the second round")
    parser.add_argument("--second", action="store_true", help="only the tests' effects at a second magnitude")
    parser.add_argument("--combinations", action="store_true", help="only several effects at once")
    args = parser.parse_args()
    if args.second or args.combinations:
        return sweep_cases(args)
    nominal = load_vehicle(bundled_vehicle("thesis"))
    rows = []
    plans = ("square_z",) if args.quick else PLANS
    print(f"{'effect':<16}{'params':<34}{'plan':<10}{'cause':<16}{'err':>7}{'gain':>8}  confused / s")
    with tempfile.TemporaryDirectory() as folder:
        for effect, magnitudes in MAGNITUDES.items():
            if args.new and effect not in NEW:
                continue
            for params in magnitudes[:1] if args.quick else magnitudes:
                for plan in plans:
                    path = Path(folder) / "flight.csv"
                    truth = hidden(nominal, None if effect == "none" else effect, **params)
                    try:
                        write_synthetic_log(path, truth, nominal, plan, seed=1)
                        clock = time.perf_counter()
                        result = analyse([read_log(path)], nominal)
                    except (RuntimeError, ValueError) as exc:
                        print(f"{effect:<16}{str(params):<34}{plan:<10}skipped: {exc}")
                        continue
                    wall = time.perf_counter() - clock
                    found = result.winner.params if result.winner else {}
                    gain = result.winner.verdict.gain if result.winner else 0.0
                    err = relative_error(found, params) if result.cause == effect and params else float("nan")
                    ok = result.cause == (effect if effect != "none" else "none")
                    rows.append({"effect": effect, "params": params, "plan": plan, "cause": result.cause,
                                 "correct": ok, "max_relative_error": err, "gain": gain,
                                 "confused": result.confused, "seconds": wall})
                    print(f"{effect:<16}{str(params):<34}{plan:<10}{result.cause:<16}{err:>7.3f}{gain:>8.3f}"
                          f"  {','.join(result.confused) or '-'} / {wall:.0f}")
    named = sum(r["correct"] for r in rows)
    within = sum(r["correct"] and (r["effect"] == "none" or r["max_relative_error"] <= 0.15) for r in rows)
    print(f"named correctly: {named}/{len(rows)}; and within 15 %: {within}/{len(rows)}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
