"""SPEC §14's SITL report: the true flight against the runtime's log, and its plots.

`build_report` reads OUT/truth.csv (the simulator's true state) and the runtime's flight log
under OUT/logs: completed, per-waypoint steady-state error of the true position (waypoint
times count from `arm`), estimator RMSE against the true state while flying, tick
statistics and the supervisor's events.

`completed` (SPEC §14 v2) only when the flight ran its whole length, the runtime never
terminated it, the vehicle stayed within SPEC §6's limits, every waypoint whose
steady-state window the flight reached was held within WAYPOINT_TOLERANCE_M, and the last
second of the flight too (a hover shorter than its segment is judged on that). Otherwise
`end_reason` says which (`arm_refused`, `terminated`, `hit_floor`: met the floor faster than
the campaign's survival limit, `tumbled`, `outside_limits`, `timed_out`: the time ran out
before the waypoints were reached and held) and `reason`
(also `end_detail`) says it in words, with the numbers.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from firmware_py.loop import MODE_INDEX
from firmware_py.supervisor import Mode
from sim import rotations
from sim.flight import ATTITUDE_LIMIT_RAD
from sim.flightlog import read_log
from sim.trajectories import steady_state_errors
from sitl.campaign import SURVIVAL_IMPACT_MPS, survival
from sitl.simulator import get_scenario


def runtime_log(out: Path):
    """The runtime's flight log (first part) and its summary."""
    logs = list((out / "logs").glob("flight-*[0-9].csv"))      # first parts; one per flight
    if not logs:
        raise RuntimeError(f"{out / 'logs'}: the runtime wrote no flight log")
    path = max(logs, key=lambda p: p.stat().st_mtime_ns)
    summary = path.with_suffix(".summary.json")
    return read_log(path), json.loads(summary.read_text()) if summary.exists() else {}


WAYPOINT_TOLERANCE_M = 0.1
"""The steady-state error [m] a waypoint may have and still count as reached and held."""
HOLD_WINDOW_S = 1.0
"""The end of the flight judged as a hold of its last target [s] (SPEC §7's window)."""


def end_of_flight(*, armed: bool, refusal: str | None, terminated: dict | None, within_limits: bool,
                  max_tilt_rad: float | None, reached: bool, flown_s: float, length_s: float,
                  errors: np.ndarray, hold_error_m: float | None, waypoints,
                  limit_broken: str | None = None, floor_impact_mps: float = 0.0) -> tuple[str, str | None]:
    """(end_reason, reason in words or None when completed), first failing check first.
    limit_broken: the SPEC §6 limit the simulator stopped the flight at ("attitude", "box");
    floor_impact_mps: the fastest meeting with the floor once armed."""
    if not armed:
        return "arm_refused", f"never armed: {refusal or 'no arm accepted'}"
    if terminated is not None:
        return "terminated", f"terminated at t = {terminated['t']:.2f} s: {terminated['reason']}"
    if floor_impact_mps > SURVIVAL_IMPACT_MPS:
        return "hit_floor", (f"met the floor at {floor_impact_mps:.2f} m/s (more than "
                             f"{SURVIVAL_IMPACT_MPS:g} m/s)")
    if not within_limits:
        if limit_broken == "box":
            return "outside_limits", "left SPEC §6's box (|x|, |y| ≤ 3 m, altitude ≤ 3 m)"
        seen = "" if max_tilt_rad is None else f", {math.degrees(max_tilt_rad):.0f}° of tilt seen"
        return "tumbled", f"attitude beyond SPEC §6's {math.degrees(ATTITUDE_LIMIT_RAD):.0f}° limit{seen}"
    if not reached:
        return "timed_out", f"the flight ended after {flown_s:.2f} s of its {length_s:.2f} s"
    for i, error in enumerate(errors):
        if np.isfinite(error) and error > WAYPOINT_TOLERANCE_M:
            return "timed_out", (f"waypoint {i + 1} {tuple(float(v) for v in waypoints[i])} not reached: "
                                 f"steady-state error {error:.3f} m (limit {WAYPOINT_TOLERANCE_M} m)")
    if hold_error_m is None or not hold_error_m <= WAYPOINT_TOLERANCE_M:
        shown = "none flown" if hold_error_m is None else f"{hold_error_m:.3f} m"
        return "timed_out", (f"the last {HOLD_WINDOW_S:g} s off its target: mean error {shown} "
                             f"(limit {WAYPOINT_TOLERANCE_M} m)")
    return "completed", None


def _finite(values) -> float | None:
    value = float(values)
    return value if math.isfinite(value) else None


def tick_cpu(flight) -> dict:
    """The ticks' thread CPU time (what our code cost, whatever the machine did meanwhile) and
    the share of ticks the thread was preempted in (their wall time holds someone else's)."""
    if "compute_cpu_us" not in flight.columns:
        return {"compute_cpu_p50_ms": None, "compute_cpu_p99_ms": None, "preempted_fraction": None}
    cpu = flight["compute_cpu_us"] / 1e3
    return {"compute_cpu_p50_ms": _finite(np.percentile(cpu, 50)),
            "compute_cpu_p99_ms": _finite(np.percentile(cpu, 99)),
            "preempted_fraction": _finite(np.mean(flight["preempted"] > 0.5))}


def _rejected_poses(summary: dict) -> int | None:
    """Poses refused by the runtime: by its link (no pose at all) and by its validator."""
    validator = summary.get("pose", {}).get("rejected_total")
    link = summary.get("link", {}).get("poses_rejected")
    return None if validator is None and link is None else (validator or 0) + (link or 0)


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
    flown_s = float(tau[flown][-1]) if flown.any() else 0.0
    reached = bool(flown.any() and flown_s >= length - 2 * period_s)
    events = [{"t": _finite(e.get("t", math.nan) - t0) if isinstance(e.get("t"), int | float) else None,
               "mode": e.get("to_mode", e.get("mode")), "from": e.get("from_mode"), "reason": e.get("reason")}
              for e in summary.get("events", [])]
    terminated = [e for e in events if e["mode"] == Mode.TERMINATED.name and e["from"] != e["mode"]]
    tilt = rotations.tilt(truth.quaternion[flown]) if flown.any() else np.zeros(0)
    max_tilt = _finite(tilt.max()) if tilt.size else None
    hold = flown & (tau >= flown_s - HOLD_WINDOW_S)
    target = truth.stack(("target_x", "target_y", "target_z"))
    hold_error = _finite(np.linalg.norm(truth.position[hold] - target[hold], axis=1).mean()) \
        if hold.any() else None
    refusals = [e["reason"] for e in events if e["mode"] == e["from"] == Mode.DISARMED.name]
    end_reason, reason = end_of_flight(
        armed=any(e["mode"] == Mode.ARMED.name for e in events), refusal=summary.get("arm_refusal")
        or (refusals[0] if refusals else None), terminated=terminated[0] if terminated else None,
        within_limits=bool(side["completed"]), max_tilt_rad=max_tilt, reached=reached, flown_s=flown_s,
        length_s=length, errors=errors, hold_error_m=hold_error, waypoints=scenario.trajectory.waypoints,
        limit_broken=side.get("limit_broken"), floor_impact_mps=survival(truth)["max_impact_mps"])
    return {
        # a flight the runtime terminated (motors cut) lies on the floor "within limits": not completed
        "completed": end_reason == "completed",
        "end_reason": end_reason,
        "reason": reason,
        "end_detail": reason,
        "max_tilt_rad": max_tilt,
        "hold_error_m": hold_error,
        "terminated_at_s": terminated[0]["t"] if terminated else None,
        "trajectory": scenario.trajectory.name,
        "scenario": scenario.name,
        "steady_state_error_m": [_finite(e) for e in errors],
        "max_steady_state_error_m": _finite(np.nanmax(errors)) if np.isfinite(errors).any() else None,
        "estimator": {"vel_rmse_mps": vel, "rate_rmse_radps": rate, "vel_rmse_uvw_mps": vel_axes,
                      "rate_rmse_pqr_radps": rate_axes, "ticks_compared": int(valid.sum())},
        "tick": {"compute_p50_ms": _finite(np.percentile(compute, 50)),
                 "compute_p99_ms": _finite(np.percentile(compute, 99)),
                 **tick_cpu(flight),
                 "jitter_p99_ms": _finite(np.percentile(jitter, 99)),
                 "deadline_misses": int(summary.get("deadline_misses", flight["deadline_misses"][-1])),
                 "ticks": int(summary.get("ticks", len(flight)))},
        "events": events,
        "arm_refusal": summary.get("arm_refusal"),
        "target_trim_m": summary.get("target_trim_m"),
        "recovery": summary.get("recovery"),
        "rejected_poses": _rejected_poses(summary),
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
