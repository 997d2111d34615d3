"""The flight runtime's tick: what our code costs, apart from what the machine did meanwhile.

The real `flight-runtime` process flies the SITL simulator process (sitl.launch, real Zenoh
on loopback, 100 Hz poses, real time, control at the policy's period: 50 Hz for the thesis
policies, 250 Hz for hover_250hz.onnx); its flight log holds, per tick, each stage's wall and
thread CPU time and whether the thread was preempted (an involuntary context switch during
the tick). Over the ticks flown in FLYING (the policy runs: the whole critical path), per run:

- per stage (pose, estimate, supervise, observe, policy, write, handoff) and for the whole
  tick: thread CPU p50/p99 and wall p50/p99 over the ticks that were not preempted;
- the preempted ticks counted and their wall p50/p99 reported apart (someone else's time);
- `inference_cpu_*`: the policy's own onnxruntime inference, `InferenceSession.run` on one
  observation, back to back in this process right after the flight (so under the same load);
  `tick_over_inference` is the tick's CPU p50 over it;
- `clocks_cpu_us`: what the per-stage timing itself costs a tick (`TickTimer`, measured here);
- `jitter_p99_ms`, `deadline_misses`: wake-up lateness and control periods skipped;
- the machine's load: the CPU time every process used over the run, in cores (`/proc/stat`),
  and the load average at the end.

Each figure is the median over `--runs` runs of `--duration` s (default 3 × 60 s). The policy
is policy/models/position.onnx when it exists; otherwise a thesis-sized actor (400-300) whose
weights are zero but for a hover bias (an ONNX graph's cost does not depend on its weights).
`--policy pid` times the PID baseline instead (no inference figures). `spin_jitter_p99_ms` /
`sleep_jitter_p99_ms`: the scheduler alone, with and without its final 0.2 ms spin, 2000 ticks
at 5 ms each. Targets: tick CPU p50 ≤ 0.12 ms, p99 ≤ 0.25 ms, and ≤ 8× the inference's p50.
Run with no arguments; `--json OUT` also writes the figures as one flat JSON object.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware_py.loop import MODE_INDEX, STAGES  # noqa: E402
from firmware_py.scheduler import FixedRateScheduler, TickTimer  # noqa: E402
from firmware_py.supervisor import Mode  # noqa: E402
from sim.vehicle import bundled_vehicle, load_vehicle  # noqa: E402

TARGETS = {"tick_cpu_p50_ms": 0.12, "tick_cpu_p99_ms": 0.25, "tick_over_inference": 8.0}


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


def machine_cpu_s() -> float:
    """CPU time every process of the machine used so far [s] (/proc/stat, all but idle and iowait)."""
    with open("/proc/stat") as f:
        fields = [int(v) for v in f.readline().split()[1:]]
    busy = sum(fields) - fields[3] - fields[4]
    return busy / os.sysconf("SC_CLK_TCK")


def sitl_flight(policy: str, duration: float, out: Path):
    """Fly once in real time; returns the runtime's flight log and the SITL report."""
    from sitl.launch import fly
    from sitl.report import runtime_log
    from tools.sitl_cmd import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--scenario", "hover", "--policy", policy, "--duration", str(duration),
                              "--out", str(out), "--no-plots"])
    report = fly(args)
    return runtime_log(out)[0], report


def percentile_ms(values_us: np.ndarray, q: float) -> float:
    return float(np.percentile(values_us, q)) / 1e3 if len(values_us) else math.nan


def tick_figures(flight) -> dict[str, float]:
    """Per stage and per tick, CPU and wall p50/p99 of the unpreempted FLYING ticks [ms]; the
    preempted ones counted and their wall time apart."""
    flying = flight["mode"] == MODE_INDEX[Mode.FLYING]
    preempted = flying & (flight["preempted"] > 0.5)
    clean = flying & ~preempted
    out: dict[str, float] = {"ticks": int(flying.sum()), "preempted_ticks": int(preempted.sum()),
                             "preempted_fraction": float(preempted.sum() / max(flying.sum(), 1))}
    for name, wall, cpu in [(s, f"{s}_us", f"{s}_cpu_us") for s in STAGES] + [("tick", "compute_us",
                                                                                "compute_cpu_us")]:
        for q in (50, 99):
            out[f"{name}_cpu_p{q}_ms"] = percentile_ms(flight[cpu][clean], q)
            out[f"{name}_wall_p{q}_ms"] = percentile_ms(flight[wall][clean], q)
    for q in (50, 99):
        out[f"preempted_wall_p{q}_ms"] = percentile_ms(flight["compute_us"][preempted], q)
    stages_cpu = np.column_stack([flight[f"{s}_cpu_us"][clean] for s in STAGES])
    out["stages_over_tick_cpu_max"] = float(np.max(stages_cpu.sum(axis=1) / np.maximum(
        flight["compute_cpu_us"][clean], 1e-9))) if clean.any() else math.nan
    return out


def cpu_percentiles(call, n: int = 5000, warmup: int = 200) -> tuple[float, float]:
    """Thread CPU p50, p99 of `call()` back to back [ms]."""
    for _ in range(warmup):
        call()
    clock, times = time.thread_time_ns, np.zeros(n)
    for i in range(n):
        c0 = clock()
        call()
        times[i] = clock() - c0
    return float(np.percentile(times, 50)) / 1e6, float(np.percentile(times, 99)) / 1e6


def inference_cpu(policy_path: str) -> tuple[float, float]:
    """The policy's own onnxruntime inference on one observation [ms] (p50, p99)."""
    from policy.loader import load_policy

    policy = load_policy(policy_path)
    feed = {"obs": np.zeros((1, policy.obs_dim), np.float32)}
    feed["obs"][0, 2] = -1.0
    if policy.state_dim:
        feed["state"] = policy.initial_state(1)
    session = policy.session
    return cpu_percentiles(lambda: session.run(None, feed))


def clocks_cpu_us() -> float:
    """What timing one tick's stages costs [µs, median CPU]: TickTimer's begin, a mark per stage, end."""
    timer = TickTimer(STAGES)
    indices = range(len(STAGES))

    def one_tick():
        timer.begin()
        for i in indices:
            timer.mark(i)
        timer.end()

    return cpu_percentiles(one_tick)[0] * 1e3


def scheduler_jitter(spin_s: float, ticks: int = 2000, period_s: float = 0.005) -> float:
    sched = FixedRateScheduler(period_s, spin_s=spin_s)
    sched.start()
    late = np.zeros(ticks)
    for k in range(ticks):
        sched.wait()
        late[k] = abs(sched.lateness_ns) / 1e6
    return float(np.percentile(late, 99))


def one_run(policy: str, duration: float, out: Path) -> dict[str, float]:
    busy0, wall0 = machine_cpu_s(), time.monotonic()
    flight, report = sitl_flight(policy, duration, out)
    figures = {"machine_load_cores": (machine_cpu_s() - busy0) / (time.monotonic() - wall0),
               "loadavg_1min": os.getloadavg()[0], **tick_figures(flight),
               "jitter_p99_ms": report["tick"]["jitter_p99_ms"],
               "deadline_misses": report["tick"]["deadline_misses"],
               "control_period_s": report["control_period_s"]}
    if policy != "pid":
        figures["inference_cpu_p50_ms"], figures["inference_cpu_p99_ms"] = inference_cpu(policy)
        figures["tick_over_inference"] = figures["tick_cpu_p50_ms"] / figures["inference_cpu_p50_ms"]
    figures["clocks_cpu_us"] = clocks_cpu_us()
    return figures


def print_table(figures: dict, runs: list[dict]) -> None:
    print(f"{'stage':<10}{'cpu p50':>9}{'cpu p99':>9}{'wall p50':>10}{'wall p99':>10}   [ms, unpreempted "
          f"FLYING ticks, median of {len(runs)}]")
    for name in (*STAGES, "tick"):
        cells = [figures[f"{name}_{kind}_p{q}_ms"] for kind in ("cpu", "wall") for q in (50, 99)]
        print(f"{name:<10}" + "".join(f"{v:>9.4f}" if i < 2 else f"{v:>10.4f}" for i, v in enumerate(cells)))
    print(f"\n{'figure':<26}{'median':>10}{'target':>8}   runs")
    skip = {f"{s}_{k}_p{q}_ms" for s in (*STAGES, "tick") for k in ("cpu", "wall") for q in (50, 99)}
    for key, value in figures.items():
        if key in skip and key not in TARGETS:
            continue
        target = TARGETS.get(key)
        per_run = "  ".join(f"{r[key]:.4g}" for r in runs if key in r)
        print(f"{key:<26}{value:>10.4g}{'-' if target is None else f'{target:g}':>8}   {per_run}")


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
        runs = []
        for i in range(args.runs):
            runs.append(one_run(policy, args.duration, Path(tmp) / f"run{i}"))
            print(f"run {i + 1}/{args.runs}: tick CPU p50 {runs[-1]['tick_cpu_p50_ms']:.4f} ms, "
                  f"load {runs[-1]['machine_load_cores']:.2f} cores", file=sys.stderr, flush=True)
    figures = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
    figures["spin_jitter_p99_ms"] = scheduler_jitter(0.0002)
    figures["sleep_jitter_p99_ms"] = scheduler_jitter(0.0)
    rate = 1.0 / runs[0]["control_period_s"]
    print(f"runtime tick, {Path(policy).name}, {args.runs} × {args.duration:g} s real-time SITL at "
          f"{rate:g} Hz (the policy's period) on {cpu_name()}, {os.cpu_count()} cores, code in {ROOT}")
    print_table(figures, runs)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
