"""`quad discrepancy` speed: a 60 s, 50 Hz log with all nine candidates (SPEC §14 `seconds_per_60s_log`).

The flight: the PID baseline along the square_z waypoints, 12 s each (60 s), with
motion-capture noise (σ 0.5 mm, 0.2°) and 5 % lost frames, the thesis vehicle with a
hidden motor lag of 50 ms. Timed: `discrepancy.analysis.analyse` (log reading included,
plots and files not), median of --runs runs. Issue target: ≤ 60 s on this machine.
Run with no arguments; `--json OUT` also writes the figures as one flat JSON object.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

from _common import cpu_name
from _common import parser as bench_parser

from discrepancy.analysis import analyse
from discrepancy.synthetic import hidden, write_synthetic_log
from sim.flightlog import read_log
from sim.vehicle import bundled_vehicle, load_vehicle


def main() -> None:
    args = bench_parser(__doc__, runs=3).parse_args()
    nominal = load_vehicle(bundled_vehicle("thesis"))
    truth = hidden(nominal, "motor_lag", tau_s=0.05)
    times, result = [], None
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "flight.csv"
        write_synthetic_log(path, truth, nominal, "square_z_60s", seed=1)
        for _ in range(args.runs):
            clock = time.perf_counter()
            result = analyse([read_log(path)], nominal)
            times.append(time.perf_counter() - clock)
    seconds = statistics.median(times)
    print(f"quad discrepancy, 60 s / 50 Hz log, 9 candidates, on {cpu_name()}")
    print(f"{'seconds_per_60s_log':<24}{seconds:>8.1f}   (runs: {', '.join(f'{t:.1f}' for t in times)}; "
          "target <= 60)")
    print(f"{'cause':<24}{result.cause:>8}   {result.winner.params if result.winner else {}}")
    if args.json:
        Path(args.json).write_text(json.dumps({"seconds_per_60s_log": seconds}, indent=2) + "\n")


if __name__ == "__main__":
    main()
