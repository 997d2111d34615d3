"""The price of TLS: pose latency and the tick's compute, plain TCP against the secured chain.

In one run, interleaved, `--runs` real-time SITL flights each way (`sitl.launch.fly`, as
`quad sitl --scenario hover --duration D` does): plain TCP on loopback, and `--secure`
(keys made on the fly, Zenoh mutual TLS with access control for the simulator's mocap and
ground peers, MAVLink signed both ways towards the signed ground station). The order
alternates plain-secure, secure-plain, … so a drift of the machine's load falls on both.
The simulator stamps each pose with the runtime's monotonic clock (`mocap.clock: shared`),
so per flight, over what happened in FLYING:

- `transport`: the pose's source stamp → its arrival in the runtime (the summary's
  `pose.latency.delay_*`, the last 512 poses received): Zenoh, TLS and both processes'
  scheduling. The stamp is the simulator's physics deadline, so its own wake-up lateness is
  in it too, on both sides alike. This is where TLS acts.
- `pose_to_tick`: the source stamp of the pose a tick took → the start of that tick (log
  `t` + `jitter_us` − `t_source`, on the ticks that took a new pose). Mostly the phase
  between the simulator's frames and the runtime's ticks (fixed within a flight, drawn anew
  per flight, up to one pose period), so it moves with TLS only when a late delivery makes a
  tick miss the newest frame: `stale_ticks` counts the FLYING ticks that took no new pose.
- `compute`: the tick's wall time, pose in → log handoff (`compute_us`).
- the machine: load average (1 min) at the end of each flight, cores busy over it.

Each figure is the median over the runs, per side, and the difference secure − plain.
Run with no arguments (5 × 2 flights of 20 s, about 5 minutes); `--json OUT` also writes the
figures as one flat JSON object, `--keep DIR` keeps every flight's folder.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script
from runtime_tick import machine_cpu_s

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware_py.loop import MODE_INDEX  # noqa: E402
from firmware_py.supervisor import Mode  # noqa: E402

SIDES = ("plain", "secure")
ATTEMPTS = 3
"""Flights per measurement when the runtime refuses to arm (a pose older than the arming
limit on a loaded machine); the extra attempts are reported."""
LABELS = {"plain": "plain TCP", "secure": "TLS + ACL + signing"}
FIGURES = ("transport_p50_ms", "transport_p99_ms", "pose_to_tick_p50_ms", "pose_to_tick_p99_ms",
           "compute_p50_ms", "compute_p99_ms", "stale_ticks", "flying_ticks",
           "loadavg_1min", "machine_load_cores")


def latency_figures(flight, summary: dict) -> dict[str, float]:
    """One flight's figures from its runtime log (columns by name) and summary; ValueError
    when the flight never flew or its summary holds no pose delays."""
    flying = np.asarray(flight["mode"]) == MODE_INDEX[Mode.FLYING]
    if not flying.any():
        raise ValueError("the flight log has no FLYING tick: nothing to measure")
    delays = summary.get("pose", {}).get("latency", {})
    if "delay_p50_s" not in delays:
        raise ValueError("the runtime's summary has no pose.latency.delay_* (no pose received?)")
    new = flying & (np.asarray(flight["pose_new"]) > 0.5)
    tick_start = np.asarray(flight["t"]) + np.asarray(flight["jitter_us"]) * 1e-6
    pose_to_tick_ms = (tick_start - np.asarray(flight["t_source"]))[new] * 1e3
    compute_ms = np.asarray(flight["compute_us"])[flying] * 1e-3
    p = lambda values, q: float(np.percentile(values, q)) if len(values) else math.nan     # noqa: E731
    return {"transport_p50_ms": delays["delay_p50_s"] * 1e3, "transport_p99_ms": delays["delay_p99_s"] * 1e3,
            "pose_to_tick_p50_ms": p(pose_to_tick_ms, 50), "pose_to_tick_p99_ms": p(pose_to_tick_ms, 99),
            "compute_p50_ms": p(compute_ms, 50), "compute_p99_ms": p(compute_ms, 99),
            "stale_ticks": int(flying.sum() - new.sum()), "flying_ticks": int(flying.sum())}


def fly_once(secure: bool, duration: float, policy: str | None, out: Path) -> dict[str, float]:
    """One real-time hover flight (as `quad sitl`, `--secure` or not); its figures."""
    from sitl.launch import fly
    from sitl.report import runtime_log
    from tools.sitl_cmd import add_arguments, make_keys

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    argv = ["--scenario", "hover", "--duration", str(duration), "--out", str(out), "--no-plots"]
    args = parser.parse_args(argv + ([] if policy is None else ["--policy", policy]))
    if secure:
        args.keys = make_keys(out)
    for attempt in range(1, ATTEMPTS + 1):
        busy, wall = machine_cpu_s(), time.monotonic()
        report = fly(args)
        if report["end_reason"] != "arm_refused":
            break
        print(f"{out}: not flown ({report['reason']}), attempt {attempt} of {ATTEMPTS}", file=sys.stderr)
    else:
        raise RuntimeError(f"{out}: never flew in {ATTEMPTS} attempts: {report['reason']}")
    figures = latency_figures(*runtime_log(out))
    figures |= {"loadavg_1min": os.getloadavg()[0],
                "machine_load_cores": (machine_cpu_s() - busy) / (time.monotonic() - wall),
                "completed": bool(report["completed"]), "attempts": attempt}
    return figures


def medians(runs: list[dict]) -> dict[str, float]:
    return {key: statistics.median(r[key] for r in runs) for key in FIGURES}


def print_table(figures: dict, runs: dict[str, list[dict]]) -> None:
    print(f"{'figure':<22}{LABELS['plain']:>12}{LABELS['secure']:>22}{'secure - plain':>16}   per run "
          f"(plain | secure)")
    for key in FIGURES:
        plain, secure = figures[f"plain_{key}"], figures[f"secure_{key}"]
        per_run = " | ".join("  ".join(f"{r[key]:.4g}" for r in runs[side]) for side in SIDES)
        print(f"{key:<22}{plain:>12.4g}{secure:>22.4g}{secure - plain:>16.4g}   {per_run}")


def main() -> int:
    parser = bench_parser(__doc__, runs=5)
    parser.add_argument("--duration", type=float, default=20.0, help="seconds flown per flight (default 20)")
    parser.add_argument("--policy", help="P.onnx or pid (default: quad sitl's, the bundled position policy)")
    parser.add_argument("--keep", metavar="DIR", help="keep every flight's folder under DIR")
    args = parser.parse_args()
    if args.runs < 1 or not (math.isfinite(args.duration) and args.duration > 0):
        parser.error(f"--runs must be >= 1 and --duration > 0 s, got {args.runs} and {args.duration}")
    runs: dict[str, list[dict]] = {side: [] for side in SIDES}
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        for i in range(args.runs):
            for side in SIDES if i % 2 == 0 else SIDES[::-1]:
                figures = fly_once(side == "secure", args.duration, args.policy, base / f"{side}{i}")
                runs[side].append(figures)
                print(f"run {i + 1}/{args.runs} {side}: transport p50 {figures['transport_p50_ms']:.3f} ms, "
                      f"pose-to-tick p50 {figures['pose_to_tick_p50_ms']:.3f} ms, compute p50 "
                      f"{figures['compute_p50_ms']:.3f} ms, load {figures['loadavg_1min']:.1f}"
                      + ("" if figures["completed"] else "  (not completed)"), file=sys.stderr, flush=True)
    figures = {f"{side}_{key}": value for side in SIDES for key, value in medians(runs[side]).items()}
    figures["flights_not_completed"] = sum(not r["completed"] for side in SIDES for r in runs[side])
    figures["flights_refused_to_arm"] = sum(r["attempts"] - 1 for side in SIDES for r in runs[side])
    print(f"the price of TLS: {args.runs} × 2 real-time SITL hover flights of {args.duration:g} s, "
          f"interleaved, on {cpu_name()}, {os.cpu_count()} cores; medians over the runs [ms, counts, load]")
    print_table(figures, runs)
    if figures["flights_not_completed"]:
        print(f"{figures['flights_not_completed']} flight(s) not completed (see --keep DIR's report.json)")
    if figures["flights_refused_to_arm"]:
        print(f"{figures['flights_refused_to_arm']} flight(s) flown again: the runtime refused to arm")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
