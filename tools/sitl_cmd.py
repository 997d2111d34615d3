"""Software in the loop: the flight runtime flies the simulator, each in its own process.

`tools.sitl_sim` runs the vehicle, its motion capture (noise, latency, lost frames) and a
scripted ground station that sends the scenario's targets and `arm` once the runtime says it
is ready; the runtime is the real `flight-runtime` with driver `sim://`, configured from
`--config` (default firmware_py/configs/sitl.yaml) with free loopback ports. When the
flight is over the runtime gets SIGTERM, and DIR/report.json is written (SPEC §14:
completed, per-waypoint steady-state error of the true position, estimator RMSE against the
true state while flying, tick statistics, the supervisor's events), with the runtime's flight
log under DIR/logs, the simulator's truth.csv, and plots. Waypoint times count from `arm`.

example:
  quad sitl --scenario square_z --policy pid --lockstep --out demo/sitl
  quad sitl --scenario dropout --policy policy/models/position.onnx --lockstep --out runs/dropout
  sitl-bench --scenario hover --policy pid --duration 60 --out runs/sitl-rt
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from firmware_py.loop import MODE_INDEX
from firmware_py.supervisor import Mode
from firmware_py.zenoh_link import free_loopback_endpoint
from sim.errors import read_yaml
from sim.flightlog import read_log
from sim.trajectories import steady_state_errors
from tools.sitl_sim import SCENARIOS, Scenario, SimConfig, get_scenario

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = ROOT / "firmware_py" / "configs" / "sitl.yaml"
DEFAULT_POLICY = ROOT / "policy" / "models" / "position.onnx"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="square_z", choices=sorted(SCENARIOS),
                        help="what to fly: hover, a SPEC §7 trajectory, or a fault (dropout, "
                             "dropout_short, latency_spike, weak_motor, gust); default square_z")
    parser.add_argument("--policy", default=str(DEFAULT_POLICY), metavar="P.onnx|pid",
                        help="the actor to fly (a hover policy only through the hover scenarios), "
                             "or 'pid' for the PID baseline on the estimate "
                             "(default: policy/models/position.onnx)")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for report.json, logs and plots")
    parser.add_argument("--lockstep", action="store_true",
                        help="tick on the simulator's frames (deterministic, faster than real time); "
                             "default: real time, for timing")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="trajectory seconds to fly after arming (default: the whole scenario)")
    parser.add_argument("--segment-s", type=float, metavar="S",
                        help="seconds each waypoint is held (default: the scenario's, 20 s)")
    parser.add_argument("--vehicle", default=str(ROOT / "sim" / "vehicles" / "thesis.yaml"),
                        metavar="V.yaml", help="the simulated vehicle, also the runtime's (default thesis)")
    parser.add_argument("--config", default=str(DEFAULT_CONFIG), metavar="RUNTIME.yaml",
                        help="runtime configuration to start from; its endpoints, policy, vehicle, "
                             "driver, log_dir and lockstep are replaced (default: the bundled SITL one)")
    parser.add_argument("--pose-rate-hz", type=float, default=100.0, metavar="HZ",
                        help="motion-capture frames per second in real time (lockstep: one per tick)")
    parser.add_argument("--pos-sigma-m", type=float, default=0.0005, metavar="M",
                        help="motion-capture position noise, per axis (default 0.5 mm)")
    parser.add_argument("--att-sigma-deg", type=float, default=0.2, metavar="DEG",
                        help="motion-capture attitude noise, per axis (default 0.2 deg)")
    parser.add_argument("--latency-s", type=float, default=0.0, metavar="S",
                        help="fixed delivery delay of every pose (default 0)")
    parser.add_argument("--drop", type=float, default=0.0, metavar="FRACTION",
                        help="fraction of frames lost at random (default 0)")
    parser.add_argument("--seed", type=int, default=0, help="seed of noise and drops (default 0)")
    parser.add_argument("--timeout", type=float, default=900.0, metavar="S",
                        help="wall-clock limit of the whole run (default 900 s)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")


def _runtime_yaml(args, out: Path, endpoint: str) -> Path:
    base, source = read_yaml(args.config)
    if not isinstance(base, dict):
        raise ValueError(f"{source}: a runtime configuration is a mapping")
    body = base.get("body", "drone1")
    zenoh = dict(base.get("zenoh") or {})
    zenoh.update(mode="peer", connect=[endpoint], listen=[])
    policy = args.policy if args.policy == "pid" else str(Path(args.policy).resolve())
    data = {**base, "zenoh": zenoh, "policy": policy, "vehicle": str(Path(args.vehicle).resolve()),
            "driver": f"sim://{body}", "log_dir": str((out / "logs").resolve()), "lockstep": args.lockstep,
            "mavlink": None}
    path = out / "runtime.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _start(command: list[str], log_path: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("NOTIFY_SOCKET", None)
    with open(log_path, "w") as log_file:
        return subprocess.Popen(command, cwd=ROOT, env=env, stdout=log_file, stderr=subprocess.STDOUT)


def check_inputs(args) -> Scenario:
    """The scenario, once the options are known good: ValueError naming the bad one, before
    anything is written or started (`quad sitl: error: …`, exit 2)."""
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ValueError(f"--timeout must be a finite positive number of seconds, got {args.timeout}")
    for option, value in (("--duration", args.duration), ("--segment-s", args.segment_s),
                          ("--pose-rate-hz", args.pose_rate_hz)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ValueError(f"{option} must be a finite positive number, got {value}")
    for option, value in (("--pos-sigma-m", args.pos_sigma_m), ("--att-sigma-deg", args.att_sigma_deg),
                          ("--latency-s", args.latency_s)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{option} must be a finite number >= 0, got {value}")
    if not 0 <= args.drop < 1:
        raise ValueError(f"--drop is the fraction of frames lost, 0 <= FRACTION < 1; got {args.drop}")
    scenario = get_scenario(args.scenario, args.segment_s)
    if args.policy != "pid":
        from policy.loader import load_policy
        task = load_policy(args.policy).metadata["task"]     # PolicyFileError naming a bad file
        if task not in scenario.policy_tasks:
            raise ValueError(f"{args.policy}: the policy was trained for the {task!r} task, not the "
                             f"{scenario.task!r} task of scenario {scenario.name!r} (fly it with a "
                             f"{scenario.task} policy or --policy pid)")
    return scenario


def fly(args) -> dict:
    """Run both processes, then build the report; returns it (also written to DIR/report.json)."""
    from firmware_py.runtime import PID_PERIOD_S, is_pid, load_config

    scenario = check_inputs(args)
    out = Path(args.out).resolve()     # the children run from ROOT: every path they get is absolute
    out.mkdir(parents=True, exist_ok=True)
    endpoint = free_loopback_endpoint()
    config = load_config(_runtime_yaml(args, out, endpoint))         # fails here naming the key
    period = config.control_period_s
    if period is None:
        if is_pid(config):
            period = PID_PERIOD_S
        else:
            from policy.loader import load_policy
            period = load_policy(config.policy).control_period_s
    sim_config = SimConfig(
        vehicle=str(Path(args.vehicle).resolve()), scenario=scenario.name, out_dir=str(out),
        endpoint=endpoint, body=config.body, key_prefix=config.zenoh.key_prefix, lockstep=args.lockstep,
        control_period_s=period, pose_rate_hz=args.pose_rate_hz, segment_s=args.segment_s,
        duration_s=args.duration, position_sigma_m=args.pos_sigma_m,
        attitude_sigma_rad=math.radians(args.att_sigma_deg), latency_s=args.latency_s,
        drop_fraction=args.drop, seed=args.seed)
    sim_json = out / "sitl_sim.json"
    sim_json.write_text(sim_config.to_json())
    for stale in (out / "truth.csv", out / "report.json"):
        stale.unlink(missing_ok=True)
    wall = time.monotonic()
    sim = _start([sys.executable, "-m", "tools.sitl_sim", str(sim_json)], out / "sim.log")
    runtime = _start([sys.executable, "-m", "firmware_py", "--config", str(out / "runtime.yaml")],
                     out / "runtime.log")
    try:
        sim_rc = sim.wait(timeout=args.timeout)
    except subprocess.TimeoutExpired:
        sim.kill()
        sim_rc = sim.wait()
    runtime_rc = runtime.poll()
    if runtime_rc is None:
        runtime.send_signal(signal.SIGTERM)
        try:
            runtime_rc = runtime.wait(timeout=20)
        except subprocess.TimeoutExpired:
            runtime.kill()
            runtime_rc = runtime.wait()
    wall = time.monotonic() - wall
    if sim_rc != 0 or not (out / "truth.csv").exists():
        raise RuntimeError(f"the simulator failed (exit {sim_rc}); see {out / 'sim.log'}:\n"
                           + _tail(out / "sim.log") + "\nruntime:\n" + _tail(out / "runtime.log"))
    if runtime_rc != 0:
        raise RuntimeError(f"the flight runtime failed (exit {runtime_rc}); see {out / 'runtime.log'}:\n"
                           + _tail(out / "runtime.log"))
    report = build_report(out, scenario, period)
    report |= {"lockstep": args.lockstep, "controller": "pid" if is_pid(config) else str(config.policy),
               "wall_s": wall}
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    if not args.no_plots:
        report["plots"] = plot(out, report)
        (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text().splitlines()[-lines:])
    except OSError:
        return "(no output)"


def runtime_log(out: Path):
    """The runtime's flight log (first part) and its summary."""
    logs = list((out / "logs").glob("flight-*[0-9].csv"))      # first parts; one per flight
    if not logs:
        raise RuntimeError(f"{out / 'logs'}: the runtime wrote no flight log")
    path = max(logs, key=lambda p: p.stat().st_mtime_ns)
    summary = path.with_suffix(".summary.json")
    return read_log(path), json.loads(summary.read_text()) if summary.exists() else {}


def _finite(values) -> float | None:
    value = float(values)
    return value if math.isfinite(value) else None


def build_report(out: Path, scenario, period_s: float) -> dict:
    """SPEC §14's report from the truth and the runtime's log."""
    truth = read_log(out / "truth.csv")
    flight, summary = runtime_log(out)
    side = truth.sidecar
    tau = truth["tau"]
    flown = np.isfinite(tau) & (tau >= 0)
    errors = steady_state_errors(tau[flown], truth.position[flown], scenario.trajectory)
    t0 = side.get("t0_monotonic_s", 0.0)
    # the true state at each runtime tick (exact in lockstep, interpolated in real time)
    t_log = flight.t
    flying = flight["mode"] == MODE_INDEX[Mode.FLYING]
    valid = flying & (flight["est_valid"] > 0.5) & (t_log >= truth.t[0]) & (t_log <= truth.t[-1])

    def true_at(name):
        return np.interp(t_log[valid], truth.t, truth[name])

    def rmse(pairs):
        if not valid.any():
            return None, [None] * 3
        errs = np.stack([flight[est][valid] - true_at(tru) for est, tru in pairs])
        return _finite(np.sqrt(np.mean(errs**2))), [_finite(v) for v in np.sqrt(np.mean(errs**2, axis=1))]

    vel, vel_axes = rmse((("est_u", "u"), ("est_v", "v"), ("est_w", "w")))
    rate, rate_axes = rmse((("est_p", "p"), ("est_q", "q"), ("est_r", "r")))
    compute = flight["compute_us"] / 1e3
    jitter = np.abs(flight["jitter_us"]) / 1e3
    length = scenario.trajectory.duration_s if side["config"]["duration_s"] is None \
        else side["config"]["duration_s"]
    reached = bool(flown.any() and tau[flown][-1] >= length - 2 * period_s)
    events = [{"t": _finite(e.get("t", math.nan) - t0) if isinstance(e.get("t"), int | float) else None,
               "mode": e.get("to_mode", e.get("mode")), "from": e.get("from_mode"), "reason": e.get("reason")}
              for e in summary.get("events", [])]
    terminated = [e["t"] for e in events if e["mode"] == Mode.TERMINATED.name]
    return {
        # a flight the runtime terminated (motors cut) lies on the floor "within limits": not completed
        "completed": bool(side["completed"] and reached and not terminated),
        "terminated_at_s": terminated[0] if terminated else None,
        "trajectory": scenario.trajectory.name,
        "scenario": scenario.name,
        "steady_state_error_m": [_finite(e) for e in errors],
        "max_steady_state_error_m": _finite(np.nanmax(errors)) if np.isfinite(errors).any() else None,
        "estimator": {"vel_rmse_mps": vel, "rate_rmse_radps": rate, "vel_rmse_uvw_mps": vel_axes,
                      "rate_rmse_pqr_radps": rate_axes, "ticks_compared": int(valid.sum())},
        "tick": {"compute_p50_ms": _finite(np.percentile(compute, 50)),
                 "compute_p99_ms": _finite(np.percentile(compute, 99)),
                 "jitter_p99_ms": _finite(np.percentile(jitter, 99)),
                 "deadline_misses": int(summary.get("deadline_misses", flight["deadline_misses"][-1])),
                 "ticks": int(summary.get("ticks", len(flight)))},
        "events": events,
        "arm_refusal": summary.get("arm_refusal"),
        "target_trim_m": summary.get("target_trim_m"),
        "rejected_poses": summary.get("pose", {}).get("rejected_total"),
        "dropped_frames": summary.get("pose", {}).get("dropped_frames"),
        "frames": side.get("frames"), "poses_sent": side.get("poses_sent"),
        "answer_timeouts": side.get("answer_timeouts"),
        "lockstep_waits_timed_out": summary.get("lockstep_waits_timed_out"),
        "lockstep_triggers_overwritten": summary.get("lockstep_triggers_overwritten"),
        "flight_log": str(flight.path), "truth_log": str(out / "truth.csv"),
        "control_period_s": period_s, "segment_s": scenario.trajectory.segment_s,
    }


def plot(out: Path, report: dict) -> list[str]:
    """x/y/z against target, attitude, motors (tools.plots.plot_flight) and the estimator's view."""
    from sim.flight import Flight
    from sim.state import RIGID_DIM
    from tools.plots import plot_flight, pyplot, save_figure

    truth = read_log(out / "truth.csv")
    scenario = get_scenario(report["scenario"], report["segment_s"])
    tau = truth["tau"]
    flown = np.isfinite(tau) & (tau >= 0)
    if flown.sum() < 2:
        return []
    state = np.zeros((int(flown.sum()), RIGID_DIM))
    for i, name in enumerate(("x", "y", "z", "u", "v", "w", "qw", "qx", "qy", "qz", "p", "q", "r")):
        state[:, i] = truth[name][flown]
    flight = Flight(scenario.trajectory, report["control_period_s"], tau[flown], state,
                    truth.position[flown], truth.quaternion[flown], truth.motors[flown],
                    truth.stack(("target_x", "target_y", "target_z"))[flown], report["completed"])
    paths = [str(plot_flight(flight, out / "flight.png", f"SITL {report['scenario']} "
                                                         f"({report['controller']})"))]
    log, _ = runtime_log(out)
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for ax, names, unit in ((axes[0], "uvw", "m/s"), (axes[1], "pqr", "rad/s")):
        for i, name in enumerate(names):
            ax.plot(truth.t, truth[name], color=f"C{i}", linewidth=0.8, label=f"{name} true")
            ax.plot(log.t, log[f"est_{name}"], color=f"C{i}", linestyle="--", linewidth=0.8,
                    label=f"{name} estimated")
        ax.set_ylabel(f"body {'velocity' if unit == 'm/s' else 'rates'} [{unit}]")
        ax.legend(loc="upper right", ncol=3, fontsize=8)
    axes[1].set_xlabel("time [s]")
    paths.append(str(save_figure(plt, fig, axes, out / "estimator.png", "estimate against the true state")))
    return paths


def print_report(report: dict) -> None:
    errors = report["steady_state_error_m"]
    print(f"SITL {report['scenario']} ({report['controller']}, "
          f"{'lockstep' if report['lockstep'] else 'real time'}): "
          f"completed {report['completed']}, {report['tick']['ticks']} ticks in {report['wall_s']:.1f} s")
    print("waypoint  steady-state error [m]")
    for i, e in enumerate(errors):
        print(f"{i + 1:>8}  {'-' if e is None else f'{e:.4f}'}")
    worst = report["max_steady_state_error_m"]
    print(f"     max  {'-' if worst is None else f'{worst:.4f}'}")
    est, tick = report["estimator"], report["tick"]
    fmt = lambda v: "-" if v is None else f"{v:.4f}"                       # noqa: E731
    print(f"estimator RMSE: velocity {fmt(est['vel_rmse_mps'])} m/s, "
          f"rates {fmt(est['rate_rmse_radps'])} rad/s")
    print(f"tick: compute p50 {fmt(tick['compute_p50_ms'])} ms, p99 {fmt(tick['compute_p99_ms'])} ms, "
          f"jitter p99 {fmt(tick['jitter_p99_ms'])} ms, deadline misses {tick['deadline_misses']}")
    for event in report["events"]:
        t = "-" if event["t"] is None else f"{event['t']:.2f}"
        print(f"  t={t} s  {event['from']} -> {event['mode']}  {event['reason'] or ''}")


def run(args: argparse.Namespace) -> int:
    try:
        report = fly(args)
    except RuntimeError as exc:
        print(f"quad sitl: {exc}", file=sys.stderr)
        return 1
    print_report(report)
    print(f"wrote {Path(args.out) / 'report.json'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The `sitl-bench` console script: `quad sitl` on its own."""
    from tools.cli import sitl_bench_main
    return sitl_bench_main(argv)


if __name__ == "__main__":
    sys.exit(main())
