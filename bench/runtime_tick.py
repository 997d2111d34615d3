"""The flight runtime's tick in real time: the real `flight-runtime` process flies the SITL
simulator process (sitl.launch, real Zenoh on loopback, 100 Hz poses, control at the
policy's period: 50 Hz for the thesis policies, 250 Hz for hover_250hz.onnx) and
its flight log gives, per run:

- `compute_p50_ms`, `compute_p99_ms`: one tick's work, pose in → driver write (take the pose,
  validate, estimate, supervise, observe, policy, rotor speeds, `sim://` publish);
- `jitter_p99_ms`: |wake-up − deadline| at the 99th percentile;
- `deadline_misses`: control periods skipped because a tick could not start within its period.

Each figure is the median over `--runs` runs of `--duration` s (default 3 × 60 s). The policy
is policy/models/position.onnx when it exists; otherwise a thesis-sized actor (400-300) whose
weights are zero but for a hover bias, so it flies open loop at hover and the run is not cut
short by a crash (an ONNX graph's cost does not depend on its weights). `--policy pid` times
the PID baseline instead. `spin_jitter_p99_ms` / `sleep_jitter_p99_ms`: the scheduler alone,
with and without its final 0.2 ms spin, 2000 ticks at 5 ms each — whether the spin helps.
Targets: compute p50 ≤ 0.2 ms, p99 ≤ 0.5 ms, jitter p99 ≤ 1 ms, no missed deadline.
Run with no arguments; `--json OUT` also writes the figures as one flat JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware_py.scheduler import FixedRateScheduler  # noqa: E402
from sim.vehicle import bundled_vehicle, load_vehicle  # noqa: E402

TARGETS = {"compute_p50_ms": 0.2, "compute_p99_ms": 0.5, "jitter_p99_ms": 1.0, "deadline_misses": 0}


def hover_actor(path: Path) -> Path:
    """A 400-300 actor that outputs the hover speed whatever it sees (weights zero, a bias)."""
    import onnx
    import torch
    from onnx import numpy_helper

    from training.export import actor_to_onnx, set_metadata
    from training.td3 import Actor

    vehicle = load_vehicle(bundled_vehicle("thesis"))
    low, high = float(vehicle.actuator.min), float(vehicle.actuator.max)
    hover = 2 * (vehicle.hover_command() - low) / (high - low) - 1
    actor = Actor(15, -np.ones(4), np.ones(4), (400, 300))
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
    model = actor_to_onnx(actor)
    last = [i for i in model.graph.initializer if i.name.startswith("b")][-1]      # the output layer
    last.CopyFrom(numpy_helper.from_array(np.full(4, math.atanh(hover), np.float32), last.name))
    set_metadata(model, {"obs_layout": "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz", "action_low_rad_s": low,
                         "action_high_rad_s": high, "control_period_s": 0.02, "task": "position",
                         "reward": "type2", "vehicle_sha256": vehicle.sha256(), "train_steps": 0, "seed": 0,
                         "producer_version": "bench/runtime_tick.py hover actor"})
    onnx.save(model, str(path))
    return path


def sitl_run(policy: str, duration: float, out: Path) -> dict:
    from sitl.launch import fly
    from tools.sitl_cmd import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--scenario", "hover", "--policy", policy, "--duration", str(duration),
                              "--out", str(out), "--no-plots"])
    report = fly(args)
    return {**report["tick"], "control_period_s": report["control_period_s"]}


def scheduler_jitter(spin_s: float, ticks: int = 2000, period_s: float = 0.005) -> float:
    sched = FixedRateScheduler(period_s, spin_s=spin_s)
    sched.start()
    late = np.zeros(ticks)
    for k in range(ticks):
        sched.wait()
        late[k] = abs(sched.lateness_ns) / 1e6
    return float(np.percentile(late, 99))


def main() -> int:
    parser = bench_parser(__doc__, runs=3)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    parser.add_argument("--policy", help="P.onnx or pid (default: the bundled position policy, else "
                                         "the hover actor)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        policy = args.policy
        if policy is None:
            bundled = ROOT / "policy" / "models" / "position.onnx"
            policy = str(bundled if bundled.exists() else hover_actor(Path(tmp) / "hover.onnx"))
        runs = [sitl_run(policy, args.duration, Path(tmp) / f"run{i}") for i in range(args.runs)]
    figures = {key: statistics.median(r[key] for r in runs) for key in TARGETS}
    figures["spin_jitter_p99_ms"] = scheduler_jitter(0.0002)
    figures["sleep_jitter_p99_ms"] = scheduler_jitter(0.0)
    rate = 1.0 / runs[0]["control_period_s"]
    print(f"runtime tick, {Path(policy).name}, {args.runs} × {args.duration:g} s real-time SITL at "
          f"{rate:g} Hz (the policy's period) on {cpu_name()}")
    print(f"{'figure':<22}{'median':>10}{'target':>10}   runs")
    for key, value in figures.items():
        target = TARGETS.get(key)
        per_run = "  ".join(f"{r[key]:.3f}" for r in runs) if key in TARGETS else ""
        shown = "-" if target is None else f"{target:g}"
        print(f"{key:<22}{value:>10.3f}{shown:>10}   {per_run}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
