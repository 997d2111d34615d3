"""The swap step of `quad discrepancy` on the look-alike it was built for: unequal motors.

A thrust gain with a constant torque bias, hidden together (thesis vehicle, PID baseline
designed for the nominal vehicle, square_z at 30 s or `dash`, noise 0.5 mm / 0.2°, 5 % lost
frames, seed 1). Unequal motors (`motor_gains`) are a thrust gain and a roll/pitch torque
at once, so forward selection names them first. Each case is analysed twice, without the
swap step (`SwapConfig(pool=0)`: nothing to pair) and with it, and the true effects at their
true values are flown on the same held-out windows: how much better the truth predicts than
what forward selection named says whether the data can tell the two apart at all (the
selection thresholds ask for 1 % of the held-out error, z ≥ 2).

Printed per case: the causes without and with the swap step, the parameters, the swaps taken,
the look-alikes, the truth's held-out gain on forward selection's answer and both times.
Run with no arguments; `--json OUT` writes the rows.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import parser as bench_parser

from discrepancy.analysis import AnalysisConfig, analyse
from discrepancy.candidates import candidates, combine
from discrepancy.selection import held_out, judge
from discrepancy.swap import SwapConfig
from discrepancy.synthetic import hidden, write_synthetic_log
from sim.flightlog import read_log
from sim.vehicle import bundled_vehicle, load_vehicle

CASES = [
    ((0.03, -0.02, 0.0), 1.05, "square_z_30s"),      # docs/discrepancy.md's greedy case
    ((-0.025, 0.02, 0.0), 0.96, "square_z_30s"),     # bench/discrepancy_sweep.py --combinations
    ((0.06, -0.04, 0.0), 1.05, "square_z_30s"),
    ((0.1, -0.07, 0.0), 1.05, "square_z_30s"),       # tests/discrepancy/test_discrepancy_swap.py
    ((0.06, -0.04, 0.0), 1.05, "dash"),
]
"""(torque bias tx, ty, tz [N m], thrust gain k, plan)."""


def _rounded(params: dict) -> dict:
    return {k: [round(x, 4) for x in v] if isinstance(v, list) else round(v, 4) for k, v in params.items()}


def truth_gain(result, nominal, bias, k) -> tuple[float, float]:
    """Held-out gain and z of the true effects at their true values over forward selection's answer."""
    pool = {c.effect: c for c in candidates(nominal, False)}
    truth = combine([pool["thrust_gain"], pool["torque_bias"]])
    theta = np.tile([k, *bias], (2, 1))
    held = held_out(nominal, truth, theta, result.score_windows, result.config.shooting,
                    reference=result.nominal)
    verdict = judge(result.final, held, 0)
    return verdict.gain, verdict.z


def main() -> None:
    args = bench_parser(__doc__).parse_args()
    nominal = load_vehicle(bundled_vehicle("thesis"))
    greedy = dataclasses.replace(AnalysisConfig(), swap=SwapConfig(pool=0))
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for bias, k, plan in CASES:
            path = Path(folder) / "flight.csv"
            effects = {"torque_bias": dict(zip(("tx_nm", "ty_nm", "tz_nm"), bias)), "thrust_gain": {"k": k}}
            write_synthetic_log(path, hidden(nominal, effects), nominal, plan, seed=1)
            log = read_log(path)
            clock = time.perf_counter()
            before = analyse([log], nominal, greedy)
            before_s = time.perf_counter() - clock
            clock = time.perf_counter()
            after = analyse([log], nominal)
            after_s = time.perf_counter() - clock
            gain, z = truth_gain(before, nominal, bias, k)
            row = {"torque_bias": list(bias), "thrust_gain": k, "plan": plan,
                   "forward": {c.effect: _rounded(c.params) for c in before.causes},
                   "with_swap": {c.effect: _rounded(c.params) for c in after.causes},
                   "swaps": [f"{t.replaced} -> {t.label}" for t in after.swaps if t.accepted],
                   "confused_with": {c.effect: c.confused for c in after.causes},
                   "truth_gain_over_forward": gain, "truth_z": z,
                   "gain_forward": before.gain, "gain_with_swap": after.gain,
                   "seconds_forward": before_s, "seconds_with_swap": after_s}
            rows.append(row)
            print(f"bias {bias} k {k} {plan}: forward {row['forward']} "
                  f"(gain {before.gain:.4f}, {before_s:.1f} s)")
            print(f"  truth over forward's answer: gain {gain:+.4f}, z {z:.1f}")
            print(f"  with swap {row['with_swap']} (gain {after.gain:.4f}, {after_s:.1f} s); "
                  f"swaps {row['swaps'] or 'none'}; confused {row['confused_with']}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
