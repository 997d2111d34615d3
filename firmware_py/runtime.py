"""The flight runtime assembled from one RuntimeConfig: build, run, shut down cleanly.

`build_runtime(config)` opens everything the loop needs — the vehicle, the controller (the
ONNX policy, or `policy: pid`, the PID cascade of `sim.controllers.pid` on the estimate: a
baseline before a trained position policy exists), the Zenoh session and link, the driver
(`sim://` shares the session; in lockstep its time stamps are the tick's simulated time, so
the simulator knows which frame a command answers), the pose validator, estimator,
supervisor, the background log writer and MAVLink — and `Runtime.run()` ticks until SIGTERM
or SIGINT: the driver's own SIGTERM handler puts the motors to the disarm value at once, the
loop ends within one tick, the log is drained and closed, and `run` returns 0.

A policy whose metadata does not match the vehicle or the configuration does not stop the
runtime: the supervisor refuses to arm, naming the key (status `ready_reason`, STATUSTEXT).

A telemetry thread, at `status_rate_hz` of wall time (so in lockstep too), publishes
`quad/<body>/status`, sends MAVLink telemetry and STATUSTEXT on every transition, and
collects MAVLink commands for the loop. systemd learns READY=1 when the loop starts and
WATCHDOG=1 from the loop itself at half the watchdog interval.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from drivers import open_driver
from estimation.estimator import EstimatorConfig, PoseEstimator, StateEstimate
from firmware_py import notify
from firmware_py.config import RuntimeConfig, load_runtime_config, missing_security, parse_runtime_config
from firmware_py.logwriter import BackgroundLogWriter
from firmware_py.loop import GROUND_HEARTBEAT, LOG_COLUMNS, FlightLoop
from firmware_py.pose import PoseValidator
from firmware_py.scheduler import FixedRateScheduler, LockstepScheduler
from firmware_py.supervisor import Mode, Supervisor
from firmware_py.zenoh_link import ZenohLink, open_session
from policy.metadata import PolicyMetadataError
from policy.observation import ObservationBuilder
from sim.errors import ConfigError, read_yaml
from sim.vehicle import Vehicle, load_vehicle
from wire.messages import sitl_clock_key

log = logging.getLogger("flight-runtime")

PID = "pid"
"""`policy: pid` in runtime.yaml: fly the PID baseline instead of an ONNX policy."""
PID_PERIOD_S = 0.02


# --- the controller slot ---------------------------------------------------------------------

class PolicyController:
    """The ONNX actor (SPEC §8 v2): SPEC §6's observation and the graph's state in → action →
    rotor speeds. The graph builds the rest of its observation itself; an artifact that
    leaves part of it to its consumer is refused (PolicyMetadataError naming what)."""

    def __init__(self, policy, control_period_s: float):
        missing = policy.metadata.left_to_consumer()
        if missing:
            raise PolicyMetadataError(
                f"{policy.path}: the graph leaves {'; '.join(missing)} to the code that flies it; "
                f"`quad export-policy --upgrade {policy.path} --out NEW.onnx` writes its self-contained "
                f"form (SPEC §8 v2)")
        self.policy = policy
        self.name = f"policy {policy.path}"
        self.observer = ObservationBuilder.from_metadata(policy.metadata, control_period_s)
        from policy.loader import SingleStep  # onnxruntime only when a policy flies

        self.step = SingleStep(policy)
        """The graph bound to preallocated input, state and output arrays: no allocation a tick."""
        self.state = self.step.state
        self.action = np.zeros(4, np.float32)
        self._trim = slice(policy.state_layout.index("trim_x"), policy.state_layout.index("trim_x") + 3) \
            if "trim_x" in policy.state_layout else None

    def reset(self) -> None:
        self.observer.reset()
        self.action[:] = 0.0
        self.step.reset()

    def resume(self) -> None:
        """Nothing to forget: the set-point trim holds the vehicle's own steady offset, which a
        landing does not change."""

    def observe(self, estimate: StateEstimate, target: np.ndarray) -> None:
        self.observer.update(estimate, target, self.action, out=self.step.obs)

    def act(self) -> np.ndarray:
        step = self.step
        step.run()
        self.action[:] = step.action[0]
        return step.rotor_speeds()

    @property
    def trim_offset(self) -> list[float] | None:
        """How far the policy's set-point trim has moved the target [m] (None: not trimmed):
        the steady error the policy alone would leave, a sim-to-real figure worth watching."""
        return None if self._trim is None else self.state[0, self._trim].tolist()


class PidController:
    """The PID cascade of `sim.controllers.pid` fed with the estimate (a baseline, and a way to
    fly SITL before a trained position policy exists)."""

    def __init__(self, vehicle: Vehicle, control_period_s: float):
        from sim.controllers.pid import PIDConfig, PIDController

        self.name = "pid"
        self.pid = PIDController(vehicle, PIDConfig.on_estimate(control_period_s))
        self.low, self.high = float(vehicle.actuator.min), float(vehicle.actuator.max)
        self.state = np.zeros((1, 13))
        self.target = np.zeros((1, 3))
        self.action = np.zeros(4)

    def reset(self) -> None:
        self.pid.reset()

    def resume(self) -> None:
        """The integrals start afresh: what they hold belongs to the flight the landing broke off
        (mid-transit, say), and kept, it carries the returning vehicle past its set-point."""
        self.pid.reset()

    def observe(self, estimate: StateEstimate, target: np.ndarray) -> None:
        state = self.state[0]
        state[0:3] = estimate.position
        state[3:6] = estimate.velocity_body
        state[6:10] = estimate.quaternion
        state[10:13] = estimate.rates
        self.target[0] = target

    def act(self) -> np.ndarray:
        omega = self.pid.update(self.state, self.target)[0]
        self.action[:] = 2.0 * (omega - self.low) / (self.high - self.low) - 1.0
        return omega


# --- configuration -----------------------------------------------------------------------------

def load_config(path: str | Path) -> RuntimeConfig:
    """`load_runtime_config`, plus `policy: pid` (no file: the PID baseline)."""
    data, source = read_yaml(path)
    if isinstance(data, dict) and isinstance(data.get("policy"), str) and data["policy"].strip() == PID:
        config = parse_runtime_config({**data, "policy": data.get("vehicle")}, source,
                                      Path(path).resolve().parent)
        return replace(config, policy=Path(PID))
    return load_runtime_config(path)


def is_pid(config: RuntimeConfig) -> bool:
    return str(config.policy) == PID


# --- the runtime -------------------------------------------------------------------------------

@dataclass
class Runtime:
    """Everything built from a RuntimeConfig; `run()` flies, `close()` releases."""

    config: RuntimeConfig
    vehicle: Vehicle
    control_period_s: float
    loop: FlightLoop
    session: Any
    link: ZenohLink
    driver: Any
    log: BackgroundLogWriter
    mavlink: Any = None
    policy_metadata: dict | None = None
    arm_refusal: str | None = None
    """Why the policy may not be armed (the differing metadata key), or None."""
    built_s: float = 0.0
    started_monotonic: float = field(default_factory=time.monotonic)
    stop: threading.Event = field(default_factory=threading.Event)
    events: list = field(default_factory=list)
    _subscribers: list = field(default_factory=list)
    _telemetry: threading.Thread | None = None
    _closed: bool = False

    # --- running -----------------------------------------------------------------------------

    def run(self, max_ticks: int | None = None) -> int:
        """Fly until SIGTERM/SIGINT (or `stop`, or max_ticks); shuts down and returns 0."""
        self._install_signals()
        self.driver.__enter__()                   # its SIGTERM handler disarms at once, then ours
        self._telemetry = threading.Thread(target=self._telemetry_loop, name="telemetry", daemon=True)
        self._telemetry.start()
        notify.ready()
        notify.status(f"flying {self.config.body}: {self.loop.controller.name}")
        try:
            self.loop.run(self.stop, max_ticks)
        finally:
            self.close()
        return 0

    def _install_signals(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return

        def on_term(signum, frame):
            self.loop.stopped_by = signal.Signals(signum).name
            self.stop.set()

        def on_int(signum, frame):                 # the same path as SIGTERM: disarm at once
            self.loop.stopped_by = "SIGINT"
            signal.raise_signal(signal.SIGTERM)

        signal.signal(signal.SIGTERM, on_term)
        signal.signal(signal.SIGINT, on_int)

    def on_transition(self, transition) -> None:
        """From the loop: remember it; the telemetry thread sends STATUSTEXT."""
        self.events.append(transition)
        log.info("%s", transition)

    # --- telemetry (its own thread) ----------------------------------------------------------

    def status(self) -> dict[str, Any]:
        loop = self.loop
        row = loop.published
        estimate = loop.estimate
        stats = loop.refresh_stats(stages=False)     # ten times a second: the tick's figures only
        total = stats.get("total", [float("nan")] * 2)
        supervisor = loop.supervisor
        ready, reason = self.ready()
        return {
            "mode": loop.mode.name, "t": loop.scheduler.t_ns * 1e-9,
            "pose_age_s": float("inf") if estimate is None else estimate.age_s,
            "tick_p50_ms": total[0], "tick_p99_ms": total[1],
            "jitter_p99_ms": stats.get("jitter", [0.0, float("nan")])[1],
            "deadline_misses": loop.scheduler.missed, "ticks": loop.ticks,
            "rejected_messages": loop.validator.rejected_total + self.link.counters.rejected
            + loop.setpoints_rejected
            + (0 if self.mavlink is None else self.mavlink.counters.signature_rejected),
            "rejected_poses": {reason: count + self.link.counters.poses_rejected_by_reason.get(reason, 0)
                               for reason, count in loop.validator.rejected.items()},
            "ready": ready, "ready_reason": reason,
            "position": row[1:4].tolist(), "target": loop.target.tolist(),
            "motors_rad_s": row[8:12].tolist(), "controller": loop.controller.name,
            "target_trim_m": getattr(loop.controller, "trim_offset", None),
            "recovery": getattr(loop.controller, "recovery", None),
            "lockstep": self.config.lockstep, "log": str(self.log.path),
            "log_dropped_rows": self.log.dropped_rows,
            "last_transition": None if not self.events else _plain_transition(self.events[-1]),
            "supervisor": getattr(supervisor, "report", dict)(),
        }

    def ready(self) -> tuple[bool, str]:
        """Would `arm` be accepted now? (the supervisor's checks; the policy's metadata)."""
        if self.arm_refusal is not None:
            return False, self.arm_refusal
        check = getattr(self.loop.supervisor, "arming_refusal", None)
        if check is None or self.loop.estimate is None:
            return self.loop.estimate is not None, "" if self.loop.estimate is not None else "no tick yet"
        reason = check(self.loop.estimate)
        return reason is None, reason or ""

    def _telemetry_loop(self) -> None:
        period = 1.0 / self.config.status_rate_hz
        sent = 0
        next_t = time.monotonic()
        while not self.stop.is_set():
            try:
                status = self.status()
                self.link.publish_status(status)
                if self.mavlink is not None:
                    while sent < len(self.events):
                        self.mavlink.statustext(_transition_text(self.events[sent]))
                        sent += 1
                    self.mavlink.send_telemetry(self._mavlink_snapshot(status))
                    for command in self.mavlink.poll():
                        self.loop.extra_commands.append(_mavlink_command(command))
                    if self.mavlink.take_heartbeat() is not None:
                        self.loop.extra_commands.append(GROUND_HEARTBEAT)
            except Exception:                          # telemetry must never take the loop down
                log.exception("telemetry")
            next_t += period
            self.stop.wait(max(0.0, next_t - time.monotonic()))

    def _mavlink_snapshot(self, status: dict):
        from firmware_py.mavlink_link import Telemetry

        row, estimate, loop = self.loop.published, self.loop.estimate, self.loop
        fields = {}
        if estimate is not None and estimate.valid:
            fields = {"position_ned": estimate.position.tolist(),
                      "velocity_ned": estimate.velocity_ned.tolist(),
                      "euler_rad": estimate.euler.tolist(), "rates_rad_s": estimate.rates.tolist()}
        load = status["tick_p50_ms"] * 1e-3 / self.control_period_s
        return Telemetry(t_s=time.monotonic() - self.started_monotonic, mode=loop.mode.name,
                         motors=row[8:12].tolist(), load_fraction=load if load == load else 0.0,
                         healthy=bool(estimate is not None and estimate.valid), **fields)

    # --- the end -----------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        loop = self.loop
        return {
            "body": self.config.body, "controller": loop.controller.name,
            "control_period_s": self.control_period_s, "lockstep": self.config.lockstep,
            "ticks": loop.ticks, "deadline_misses": loop.scheduler.missed,
            "tick_ms": loop.refresh_stats(), "stopped_by": loop.stopped_by,
            "events": [_plain_transition(e) for e in self.events],
            "pose": loop.validator.report(), "link": vars(self.link.counters).copy(),
            "mavlink": None if self.mavlink is None else asdict(self.mavlink.counters),
            "setpoints_rejected": loop.setpoints_rejected, "rows_logged": loop.rows_logged,
            "log_parts": [str(p) for p in self.log.parts], "log_dropped_rows": self.log.dropped_rows,
            "startup_s": self.built_s, "arm_refusal": self.arm_refusal,
            "lockstep_waits_timed_out": loop.lockstep_waits_timed_out,
            "lockstep_triggers_overwritten": getattr(loop.scheduler, "overwritten", 0),
            "target_trim_m": getattr(loop.controller, "trim_offset", None),
            "recovery": getattr(loop.controller, "recovery", None),
        }

    def close(self) -> None:
        """Motors to the disarm value, log drained and closed, links released; idempotent.

        Every step runs whatever an earlier one raised (a step skipped would leave a thread or
        a session that keeps the process from exiting); the first error is raised at the end.
        A summary the log disk has no room for is logged and counted as the log's loss, not
        raised: a full disk must not turn a SIGTERM into a fault."""
        if self._closed:
            return
        self._closed = True
        self.stop.set()
        notify.stopping()
        steps = [self.driver.close, self._join_telemetry, self.log.close, self._write_summary,
                 *(subscriber.undeclare for subscriber in self._subscribers), self.link.close]
        if self.mavlink is not None:
            steps.append(self.mavlink.close)
        steps.append(self.session.close)
        first: BaseException | None = None
        for step in steps:
            try:
                step()
            except Exception as exc:
                if first is None:
                    first = exc
                else:
                    log.error("while closing, after an earlier error: %s", exc)
        if first is not None:
            raise first

    def _join_telemetry(self) -> None:
        if self._telemetry is not None:
            self._telemetry.join(timeout=2.0)

    def _write_summary(self) -> None:
        summary_path = self.log.parts[0].with_suffix(".summary.json")
        try:
            summary_path.write_text(json.dumps(self.summary(), indent=2, default=_jsonable) + "\n")
        except OSError as exc:
            summary_path.unlink(missing_ok=True)
            log.warning("%s: the flight summary could not be written: %s", summary_path, exc)


def _plain_transition(transition) -> dict:
    return transition.to_dict()


def _transition_text(transition) -> str:
    """STATUSTEXT: the new mode and why (long texts go out in chunks)."""
    return f"{transition.from_mode.name} -> {transition.to_mode.name}: {transition.reason}"


def _mavlink_command(received):
    """What MAVLink received, as the loop takes it: a command's `Command`, a setpoint's position."""
    from firmware_py.mavlink_link import ReceivedSetpoint

    return tuple(received.position_ned) if isinstance(received, ReceivedSetpoint) else received.command


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, Mode):
        return value.name
    return str(value)


def _driver_uri(config: RuntimeConfig) -> str:
    uri = config.driver
    if uri.startswith("sim://") and config.zenoh.key_prefix and "key_prefix=" not in uri:
        uri += ("&" if "?" in uri else "?") + f"key_prefix={config.zenoh.key_prefix}"
    return uri


def build_runtime(config: RuntimeConfig) -> Runtime:
    """Open everything the configuration names; a bad file or value raises naming the key."""
    started = time.perf_counter()
    vehicle = load_vehicle(config.vehicle)
    metadata, refusal = None, None
    if is_pid(config):
        period = config.control_period_s or PID_PERIOD_S
        controller = PidController(vehicle, period)
    else:
        from policy.loader import load_policy

        try:
            policy = load_policy(config.policy)
            period = config.control_period_s or policy.control_period_s
            controller = PolicyController(policy, period)
            if config.recovery.enabled:
                from firmware_py.recovery import RecoveringController

                controller = RecoveringController(controller, PidController(vehicle, period),
                                                  config.recovery)
        except PolicyMetadataError as exc:
            raise ConfigError(config.source, "policy", str(config.policy), str(exc)) from None
        refusal = policy.metadata.mismatch(vehicle, config.control_period_s)
    session = open_session(config.zenoh)
    resources: list = [session]
    try:
        link = ZenohLink(session, config.body, config.zenoh.key_prefix,
                         quaternion_tolerance=config.mocap.quaternion_tolerance)
        resources.insert(0, link)
        subscribers = []
        if config.lockstep:
            scheduler = LockstepScheduler(timeout_s=0.5)
            subscribers.append(session.declare_subscriber(
                sitl_clock_key(config.body, config.zenoh.key_prefix),
                lambda sample: scheduler.deliver_payload(bytes(sample.payload.to_bytes()))))
        else:
            scheduler = FixedRateScheduler(period)
        extra = {}
        if config.driver.startswith("sim://"):
            extra = {"session": session, "body": config.body}
            if config.lockstep:
                extra["clock"] = lambda: scheduler.t_ns
        driver = open_driver(_driver_uri(config), **extra)
        resources.insert(0, driver)
        mavlink = None
        if config.mavlink:
            from firmware_py.mavlink_link import MavlinkLink

            mavlink = MavlinkLink(config.mavlink, signing_key=config.mavlink_signing_key)
            resources.insert(0, mavlink)
        supervisor = Supervisor(config, vehicle, period, arm_refusal=refusal)
        estimator = PoseEstimator(config.estimator, vehicle)
        supervisor.landing.residual = estimator.model_residual
        sidecar = {"kind": "runtime", "vehicle": vehicle.to_mapping(), "vehicle_file": vehicle.source,
                   "vehicle_sha256": vehicle.sha256(), "policy_file": str(config.policy),
                   "policy": metadata or PID, "controller": controller.name, "control_period_s": period,
                   "config": config.to_mapping(), "modes": [m.name for m in Mode],
                   "start_time_unix": time.time()}
        writer = BackgroundLogWriter(config.log_dir, LOG_COLUMNS, sidecar,
                                     rotate_bytes=int(config.log_rotate_mb * 2**20))
    except BaseException:
        for resource in resources:
            resource.close()
        raise
    loop = FlightLoop(scheduler=scheduler, link=link, validator=PoseValidator(config.mocap),
                      estimator=estimator, supervisor=supervisor,
                      controller=controller, driver=driver, log=writer, setpoint=config.setpoint,
                      geofence=config.geofence, lockstep=config.lockstep, pinger=notify.WatchdogPinger())
    runtime = Runtime(config, vehicle, period, loop, session, link, driver, writer, mavlink, metadata,
                      refusal, _subscribers=subscribers)
    loop.on_transition = runtime.on_transition
    if config.cpu_affinity:
        os.sched_setaffinity(0, config.cpu_affinity)
    runtime.built_s = time.perf_counter() - started
    return runtime


EXIT_CONFIG_ERROR = 2
"""A configuration error (named: key, value, file): restarting cannot fix it, and the systemd
unit's RestartPreventExitStatus=2 keeps it from trying."""
EXIT_FAULT = 3
"""A fault of the running system, not of its configuration: the driver stalled or failed in
flight (a pigpiod that stops answering, a lost bridge), or could not be reached at start,
or the loop raised. The unit restarts it (Restart=on-failure); the runtime comes back
DISARMED."""


class RuntimeFault(Exception):
    """The flight ended on an error after start-up; `flight-runtime` exits EXIT_FAULT."""


def run_config(path: str | Path) -> int:
    """Load, build, fly: the body of `flight-runtime --config PATH`. A ValueError or OSError
    while loading or building is the configuration's (exit 2, in `__main__`) unless it is a
    `DriverFault`; anything raised while flying is a RuntimeFault (exit 3)."""
    runtime = build_runtime(load_config(path))
    log.info("built in %.3f s: %s, %s, period %.4f s%s", runtime.built_s, runtime.loop.controller.name,
             runtime.config.driver, runtime.control_period_s,
             " (lockstep)" if runtime.config.lockstep else "")
    if runtime.arm_refusal:
        log.warning("arming will be refused: %s", runtime.arm_refusal)
    if runtime.config.insecure and missing_security(runtime.config):
        log.warning("insecure: true: flying %s without %s; anyone on the network commands the motors",
                    runtime.config.driver, " and ".join(missing_security(runtime.config)))
    observer = getattr(runtime.loop.controller, "observer", None)
    if observer is not None and observer.target_trim.enabled:
        log.info("the policy flies with a set-point trim: %s", observer.target_trim.to_dict())
    differs = estimator_tuning_differences(runtime.policy_metadata, runtime.config.estimator)
    if differs:
        log.warning("the policy was trained on this runtime's estimator with another tuning: %s",
                    ", ".join(differs))
    try:
        return runtime.run()
    except Exception as exc:
        log.error("the flight ended on a fault", exc_info=True)
        raise RuntimeFault(f"{type(exc).__name__}: {exc}") from exc


def estimator_tuning_differences(metadata: dict[str, Any] | None, tuning: EstimatorConfig) -> list[str]:
    """'key: trained → configured' for each estimator setting that differs from the one a policy
    trained with --runtime-estimator learned on (metadata estimator_config); [] if none or n/a."""
    trained = (metadata or {}).get("estimator_config")
    if isinstance(trained, str):
        try:
            trained = json.loads(trained)
        except json.JSONDecodeError:
            return []
    if not isinstance(trained, dict):
        return []
    now = asdict(tuning)
    return [f"{key}: {trained[key]!r} → {now[key]!r}" for key in now
            if key in trained and trained[key] != now[key]]


