"""The control loop: timing, I/O and logging only; the decisions are the plain objects' own.

Per tick, in this order, each stage timed in wall and thread CPU time into `TickTimer`:

  pose        take the newest pose payload from the link, validate it (`PoseValidator`)
  estimate    `PoseEstimator.update(sample | None, t_tick)`: predicted to the tick time
  supervise   commands (Zenoh and MAVLink) and `Supervisor.update(...)`: mode, run the policy
              or an override, transitions (it is told the command in force, for its landing's
              prediction, and whether the ground station spoke: a command, a new setpoint or
              a heartbeat)
  observe     the controller builds its input (observation in the policy's layout, or the
              PID's state vector) from the estimate and the target
  policy      the controller's output: rotor speeds [rad/s] (only when the supervisor runs it)
  write       the driver: arm/disarm on mode changes, `write(ω)` every tick
  handoff     the log row filled in place (one preallocated array) for the background writer,
              which formats it, and for the telemetry thread, which publishes status and MAVLink

The first six are the critical path, pose in → motors out; `handoff` only copies numbers into
the preallocated row. After the clocks stop, the row gets this tick's timings, one copy goes
into the log's ring and one into `published` (the telemetry thread's snapshot). Nothing is
formatted, sent or allocated for status, MAVLink or the log on this thread; no dict or list is
built per tick except the few the links hand over (commands, transitions).

The tick time is `scheduler.t_ns` (the deadline, monotonic clock; in lockstep the simulated
time), so a log's `t` is regular and a pose's `t_receive` is on the same clock. In lockstep a
pose's receive time is the tick time (it arrived in this simulated frame).
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from estimation.estimator import PoseSample, StateEstimate
from firmware_py.scheduler import TickTimer
from firmware_py.supervisor import Mode
from wire.messages import Command, pose_frame

STAGES = ("pose", "estimate", "supervise", "observe", "policy", "write", "handoff")
POSE, ESTIMATE, SUPERVISE, OBSERVE, POLICY, WRITE, HANDOFF = range(len(STAGES))
GROUND_HEARTBEAT = "ground heartbeat"
"""In `extra_commands`: the ground station is there (a MAVLink HEARTBEAT); nothing to do."""
MODE_INDEX = {mode: i for i, mode in enumerate(Mode)}
"""A mode's number in the log's `mode` column and in MAVLink's custom_mode."""

_MEASURED = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "m1", "m2", "m3", "m4")
_EXTRA = ("frame", "t_source", "pose_new", *StateEstimate.COLUMNS, "target_x", "target_y", "target_z",
          "a1", "a2", "a3", "a4", "mode", "run_policy", "jitter_us",
          *(f"{s}_us" for s in STAGES), "compute_us", "compute_p50_ms", "compute_p99_ms",
          "deadline_misses", "rejected_poses", "compute_cpu_us", "preempted",
          *(f"{s}_cpu_us" for s in STAGES))
LOG_COLUMNS: tuple[str, ...] = _MEASURED + _EXTRA
"""The flight log's columns: SPEC §10's, then the runtime's own."""
_COL = {name: i for i, name in enumerate(LOG_COLUMNS)}


def _span(first: str, count: int) -> slice:
    return slice(_COL[first], _COL[first] + count)


POS_COLS, QUAT_COLS, MOTOR_COLS = _span("x", 3), _span("qw", 4), _span("m1", 4)
EST_COLS = _span(StateEstimate.COLUMNS[0], len(StateEstimate.COLUMNS))
TARGET_COLS, ACTION_COLS = _span("target_x", 3), _span("a1", 4)
STAGE_COLS = _span(f"{STAGES[0]}_us", len(STAGES) + 1)          # the stages, then compute_us
STAGE_CPU_COLS = _span(f"{STAGES[0]}_cpu_us", len(STAGES))
_ESTIMATE_VALUES = len(StateEstimate.COLUMNS) - 2
"""`StateEstimate.values` in the order of its COLUMNS, then age_s and valid (`_fill_row`)."""


class Controller(Protocol):
    """The controller slot: an ONNX policy or the PID baseline (`firmware_py.runtime`)."""

    name: str

    def reset(self) -> None: ...

    def resume(self) -> None:
        """A flight resumes after a failsafe landing that this controller did not fly."""

    def observe(self, estimate: StateEstimate, target: np.ndarray) -> None: ...

    def act(self) -> np.ndarray:
        """Rotor speeds [rad/s] (4,) for the last observation; `self.action` holds the raw
        action in [-1, 1]."""


class FlightLoop:
    """One tick per scheduler wake-up, until `stop` is set."""

    def __init__(self, *, scheduler, link, validator, estimator, supervisor, controller: Controller,
                 driver, log=None, setpoint: Sequence[float], geofence=None, lockstep: bool = False,
                 pinger=None, extra_commands: collections.deque | None = None,
                 on_transition: Callable[[Any], None] | None = None):
        self.scheduler, self.link, self.validator = scheduler, link, validator
        self.estimator, self.supervisor, self.controller = estimator, supervisor, controller
        self.driver, self.log, self.pinger, self.lockstep = driver, log, pinger, lockstep
        self.geofence = geofence
        self.extra_commands = extra_commands if extra_commands is not None else collections.deque()
        self.on_transition = on_transition
        self.timer = TickTimer(STAGES)
        self.target = np.array(setpoint, dtype=float)
        self.omega = np.zeros(4)
        self.action = np.zeros(4)
        self.row = np.zeros(len(LOG_COLUMNS))
        self._views = _RowViews(self.row)
        self.published = np.zeros(len(LOG_COLUMNS))
        """The last tick's row, for the telemetry thread (copied in one go at the end of a tick)."""
        self.tick_stats = np.zeros(2)
        """compute p50, p99 [ms], refreshed by the telemetry thread (`refresh_stats`)."""
        self.sample: PoseSample | None = None
        """The last accepted pose (`_pose` once one was: the validator refills it in place)."""
        self._pose = PoseSample(0, -1, np.zeros(3), np.zeros(4), 0.0)
        self._estimates = (StateEstimate.empty(), StateEstimate.empty())
        """The estimator predicts into these in turn: the one `estimate` names stays untouched
        while the next is written (the telemetry thread reads it; the landing remembers it)."""
        self.estimate: StateEstimate | None = None
        self.decision = None
        self.mode = Mode.DISARMED
        self._mode_index = MODE_INDEX[Mode.DISARMED]
        self.transitions: list = []
        self.ticks = 0
        self.rows_logged = 0
        self.setpoints_rejected = 0
        self._setpoint_seen = None
        self._driver_armed = False
        self.stopped_by: str | None = None
        self.lockstep_waits_timed_out = 0

    # --- the tick ------------------------------------------------------------------------------

    def tick(self) -> None:
        sched, timer, row = self.scheduler, self.timer, self.row
        t = sched.t_ns * 1e-9
        timer.begin(sched.lateness_ns)
        taken = self._await_frame() if self.lockstep else self.link.take_pose()
        sample = None
        if taken is not None:
            sample = self.validator.update(taken[0], t if self.lockstep else taken[1], self._pose)
            if sample is not None:
                self.sample = sample
        timer.mark(POSE)
        estimate = self.estimator.update(sample, t, self._estimates[self.ticks & 1])
        self.estimate = estimate
        timer.mark(ESTIMATE)
        commands = self.link.take_commands()
        heard = bool(commands) or bool(self.extra_commands)
        if self.extra_commands:
            commands = self._take_extra(commands)
        heard = self._follow_setpoint() or heard
        decision = self.supervisor.update(t, estimate, commands, motors=self.omega, ground_heard=heard)
        self.decision = decision
        timer.mark(SUPERVISE)
        controller = self.controller
        if decision.run_policy:
            controller.observe(estimate, self.target)
            timer.mark(OBSERVE)
            self.omega[:] = controller.act()
            self.action[:] = controller.action
            timer.mark(POLICY)
        else:
            timer.mark(OBSERVE)
            if decision.override is None:
                self.omega[:] = 0.0
            else:
                self.omega[:] = decision.override
            self.action[:] = np.nan
            timer.mark(POLICY)
        self._drive(decision.mode)
        timer.mark(WRITE)
        self.estimator.command_sent(t, self.omega)     # what the motors now run at, for its prediction
        if decision.transitions:
            self._transitions(decision)
        self.ticks += 1
        logged = self.sample is not None
        if logged:
            self._fill_row(t, sample is not None)
        timer.mark(HANDOFF)
        timer.end()
        if logged:
            self._fill_timing()
            if self.log is not None:
                self.log.append(row)
                self.rows_logged += 1
        np.copyto(self.published, row)
        if self.pinger is not None:
            self.pinger.ping_if_due(time.monotonic())

    def _take_extra(self, commands: list) -> list:
        """The link's commands, then those MAVLink handed over (setpoints taken on the way)."""
        commands = list(commands)
        extra = self.extra_commands
        while extra:
            command = extra.popleft()
            if isinstance(command, Command):
                commands.append(command)
            elif command is not GROUND_HEARTBEAT:
                self._take_setpoint(command)
        return commands

    def _await_frame(self, timeout_s: float = 0.2):
        """Lockstep: the pose and the control messages the simulator announced with this tick
        (Zenoh orders each key's messages, not messages of different keys); returns the pose."""
        sched, link = self.scheduler, self.link
        counters = link.counters
        taken = link.take_pose()
        newest = -1 if taken is None else pose_frame(taken[0])
        deadline = 0.0
        while (newest < sched.frame or counters.commands_received + counters.commands_rejected
               + counters.setpoints_received + counters.setpoints_rejected < sched.controls):
            now = time.monotonic()
            if deadline == 0.0:
                deadline = now + timeout_s
            elif now > deadline:
                self.lockstep_waits_timed_out += 1
                break
            time.sleep(2e-5)
            newer = link.take_pose()
            if newer is not None:
                taken, newest = newer, pose_frame(newer[0])
        return taken

    def _drive(self, mode) -> None:
        driver = self.driver
        flying = mode is Mode.ARMED or mode is Mode.FLYING or mode is Mode.FAILSAFE
        if flying and not self._driver_armed:
            self.controller.reset()
            driver.arm()
            self._driver_armed = True
        elif not flying and self._driver_armed:
            driver.disarm()
            self._driver_armed = False
        driver.write(self.omega.tolist() if flying else _DISARM)    # floats: cheaper to compare and pack
        if not flying:
            self.omega[:] = 0.0
        if mode is not self.mode:
            if self.mode is Mode.FAILSAFE and mode is Mode.FLYING:
                self.controller.resume()
            self.mode, self._mode_index = mode, MODE_INDEX[mode]

    def _take_setpoint(self, position) -> None:
        """A setpoint (x, y, z NED) from MAVLink or the link; refused outside the geofence."""
        x, y, z = (float(v) for v in position)
        if self.geofence is not None and self.geofence.violation(x, y, z) is not None:
            self.setpoints_rejected += 1
            return
        self.target[0], self.target[1], self.target[2] = x, y, z

    def _follow_setpoint(self) -> bool:
        """Take the link's setpoint if it is a new one; whether it was."""
        setpoint = self.link.latest_setpoint()
        if setpoint is not None and setpoint is not self._setpoint_seen:
            self._setpoint_seen = setpoint
            self._take_setpoint(setpoint.position_ned)
            return True
        return False

    def _transitions(self, decision) -> None:
        for transition in decision.transitions:
            self.transitions.append(transition)
            if self.on_transition is not None:
                self.on_transition(transition)

    def _fill_row(self, t: float, new_pose: bool) -> None:
        """Everything but the timings, copied into the preallocated row's views."""
        row, views, sample, estimate = self.row, self._views, self.sample, self.estimate
        row[0] = t
        views.position[:] = sample.position
        views.quaternion[:] = sample.quaternion
        views.motors[:] = self.omega
        row[_FRAME] = sample.frame
        row[_T_SOURCE] = sample.t_source_ns * 1e-9
        row[_POSE_NEW] = new_pose
        views.estimate[:] = estimate.values
        row[_EST_AGE] = estimate.age_s
        row[_EST_VALID] = estimate.valid
        views.target[:] = self.target
        views.action[:] = self.action
        row[_MODE] = self._mode_index
        row[_RUN_POLICY] = self.decision.run_policy
        row[_JITTER] = self.scheduler.lateness_ns * 1e-3
        row[_P50] = self.tick_stats[0]
        row[_P99] = self.tick_stats[1]
        row[_MISSES] = self.scheduler.missed
        row[_REJECTED] = self.validator.rejected_total

    def _fill_timing(self) -> None:
        """This tick's wall and CPU times [µs] (after the clocks stopped)."""
        timer, views = self.timer, self._views
        np.multiply(timer.last(), 1e-3, out=views.stages)
        cpu = timer.last_cpu_durations()
        np.multiply(cpu[:-1], 1e-3, out=views.stages_cpu)
        row = self.row
        row[_CPU] = cpu[-1] * 1e-3
        row[_PREEMPTED] = timer.preempted[(timer.count - 1) % timer.capacity]

    # --- running -------------------------------------------------------------------------------

    def refresh_stats(self, stages: bool = True) -> dict[str, list[float]]:
        """Percentiles of the recent ticks (for the telemetry thread, not the loop); `stages`:
        also per stage (`TickTimer.percentiles`), eight times the work, not for status."""
        stats = self.timer.percentiles(stages=stages)
        if "total" in stats:
            self.tick_stats[:] = stats["total"]
        return stats

    def run(self, stop: threading.Event, max_ticks: int | None = None) -> int:
        """Tick until `stop` (or max_ticks); returns the ticks run."""
        self.scheduler.start()
        start = self.ticks
        while not stop.is_set() and (max_ticks is None or self.ticks - start < max_ticks):
            if not self.scheduler.wait(stop):
                if stop.is_set():
                    break
                continue                    # lockstep: no frame yet, wait again
            self.tick()
        return self.ticks - start


class _RowViews:
    """Views of the log row's column groups, made once (a slice of an array is a new object)."""

    def __init__(self, row: np.ndarray):
        self.position, self.quaternion, self.motors = row[POS_COLS], row[QUAT_COLS], row[MOTOR_COLS]
        self.target, self.action = row[TARGET_COLS], row[ACTION_COLS]
        self.stages, self.stages_cpu = row[STAGE_COLS], row[STAGE_CPU_COLS]
        self.estimate = row[EST_COLS.start:EST_COLS.start + _ESTIMATE_VALUES]


(_FRAME, _T_SOURCE, _POSE_NEW, _EST_AGE, _EST_VALID, _MODE, _RUN_POLICY, _JITTER, _P50, _P99, _MISSES,
 _REJECTED, _CPU, _PREEMPTED) = (_COL[name] for name in (
    "frame", "t_source", "pose_new", "est_age_s", "est_valid", "mode", "run_policy", "jitter_us",
    "compute_p50_ms", "compute_p99_ms", "deadline_misses", "rejected_poses", "compute_cpu_us", "preempted"))

_DISARM = (0.0, 0.0, 0.0, 0.0)          # a disarmed driver sends its own disarm value anyway
