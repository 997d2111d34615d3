"""Wall time of `quad discrepancy` on one real 42 s, 100 Hz NanoBench flight (issue target: ≤ 30 s).

Imports --flight (default B7, as `quad import-log --format nanobench` does) with the bundled
Crazyflie 2.1 vehicle and times `discrepancy.analysis.analyse` on it (no plots, no files),
median of --runs runs; prints the seconds, the cause and the candidates it scored. On a
shared machine, run it twice with nothing else running (the load average is printed).

`--no-swap` leaves out the swap step (`discrepancy.swap`), to measure what it costs.

example:
  python bench/discrepancy_nanobench_time.py --runs 1
  python bench/discrepancy_nanobench_time.py --runs 1 --no-swap
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from discrepancy.analysis import AnalysisConfig, analyse
from discrepancy.swap import SwapConfig
from sim.flightlog import read_log
from sim.importers.nanobench import import_nanobench
from sim.vehicle import bundled_vehicle, load_vehicle

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "nanobench"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--flight", default=str(DATA / "B7_oval_medium_rep3.csv"), help="NanoBench CSV")
    parser.add_argument("--runs", type=int, default=1, help="timed runs (median reported)")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--no-swap", action="store_true", help="without the swap step (nothing to pair)")
    args = parser.parse_args()
    config = AnalysisConfig(swap=SwapConfig(pool=0)) if args.no_swap else AnalysisConfig()
    vehicle = load_vehicle(bundled_vehicle("crazyflie21"))
    with tempfile.TemporaryDirectory() as folder:
        path = import_nanobench(args.flight, vehicle=vehicle).write(Path(folder) / "flight.csv")
        log = read_log(path)
        times, result = [], None
        for _ in range(args.runs):
            clock = time.perf_counter()
            result = analyse([read_log(path)], vehicle, config)
            times.append(time.perf_counter() - clock)
    seconds = statistics.median(times)
    duration = float(log.t[-1] - log.t[0])
    print(f"quad discrepancy on {Path(args.flight).name} ({duration:.0f} s, {len(log.t)} rows), "
          f"{len(result.results)} effects scored; load average {os.getloadavg()[0]:.1f}")
    print(f"{'seconds':<12}{seconds:>8.1f}   (runs: {', '.join(f'{t:.1f}' for t in times)}; target <= 30)")
    at_bound = getattr(result.winner, "at_bound", None)
    print(f"{'cause':<12}{result.cause:>8}   {result.winner.params if result.winner else {}}"
          + (f"  at bound: {', '.join(at_bound)}" if at_bound else ""))
    print(f"{'causes':<12}{', '.join(result.cause_names) or 'none':>8}   swaps taken: "
          + (", ".join(f"{t.replaced} -> {t.label}" for t in result.swaps if t.accepted) or "none"))
    if args.json:
        Path(args.json).write_text(json.dumps({"seconds": seconds, "cause": result.cause,
                                               "causes": result.cause_names}, indent=2) + "\n")


if __name__ == "__main__":
    main()
