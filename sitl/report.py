"""SPEC §14's SITL report: the true flight against the runtime's log, and its plots.

`build_report` reads OUT/truth.csv (the simulator's true state) and the runtime's flight log
under OUT/logs: completed, per-waypoint steady-state error of the true position (waypoint
times count from `arm`), estimator RMSE against the true state while flying, tick
statistics and the supervisor's events.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from firmware_py.loop import MODE_INDEX
from firmware_py.supervisor import Mode
from sim.flightlog import read_log
from sim.trajectories import steady_state_errors
from sitl.simulator import get_scenario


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
    """x/y/z against target, attitude, motors (sim.plots.plot_flight) and the estimator's view."""
    from sim.flight import Flight
    from sim.plots import plot_flight, pyplot, save_figure
    from sim.state import RIGID_DIM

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
