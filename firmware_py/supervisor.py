"""The safety supervisor: the flight mode, and what the motors may do in it.

A plain object: `update(now_s, estimate, commands)` once a tick returns a `Decision` (the
mode, whether the policy runs, a motor override, the transitions of this tick). It reads in
three parts, after the Crazyflie firmware's supervisor:

1. **Conditions.** Each step first works out which `Condition`s hold, a pure function of
   the inputs, the state and the configuration: the command being handled, whether arming
   is blocked, the pose's freshness, loss, tilt and geofence, the time spent in the mode.
2. **Transition.** `next_rule(mode, conditions)` looks the answer up in `RULES`: per mode,
   rules in priority order, the first whose conditions all hold wins (`terminate` first in
   every mode it applies to). No rule: the mode stays.
3. **Effects, only when a rule fires:** the transition is recorded with its reason and, if
   the mode changed, the mode's clock restarts. A refused `arm` is the one rule that keeps
   the mode (DISARMED or TERMINATED, reason "arm refused: …"): recorded, so that the loop
   logs and publishes it like any other, and counted, the clock left alone.

A tick has two phases. Each command (a `wire.messages.Command`; anything else is counted in
`rejected_commands`) is a step of its own, in arrival order, on its own conditions. Then the
tick's conditions — the pose's and the clock's — step until no rule fires (at most one step
per mode): a cut failsafe goes FLYING → FAILSAFE → DISARMED within one tick.

The rules, in the order they are tried:

  DISARMED    terminate → TERMINATED; arm, an arming check failing → refused; arm → ARMED
  ARMED       terminate; disarm → DISARMED; tilted → TERMINATED; pose lost → DISARMED;
              outside the geofence → DISARMED; spin_up_s at idle done → FLYING
  FLYING      terminate; disarm, landed → DISARMED; disarm → FAILSAFE (a landing); tilted;
              pose lost → FAILSAFE; outside → FAILSAFE
  FAILSAFE    terminate; disarm, landed → DISARMED; disarm → FAILSAFE (recorded, the descent goes
              on); tilted; a commanded landing, landed → DISARMED; cut → DISARMED;
              descent of failsafe.seconds done → DISARMED
  TERMINATED  arm → refused; `reset()` → DISARMED (otherwise it stays until the runtime restarts)

Only `terminate` stops the motors in the air. A `disarm` in flight is PX4's rule: Commander
refuses to disarm a vehicle its land detector does not call landed unless the command is
forced (MAV_CMD_COMPONENT_ARM_DISARM param2 = 21196, "Disarming denied: not landed"); here it
starts the failsafe descent instead of being refused, so that the operator's intent (motors
off) is reached on the ground: the descent ends DISARMED on touchdown or after
failsafe.seconds, and never cuts, whatever failsafe.action says. Landed (`LANDED`) is a fresh
pose within LANDED_ALTITUDE_M of the altitude the vehicle was armed at, moving slower than
LANDED_SPEED_MPS. An `arm` in a tick that also carried a `disarm` or `terminate` is refused,
so that a stop and a start arriving together never leave the motors running.

Between the pose timeout (default two control periods) and failsafe_timeout_s the policy
flies on the estimator's prediction (`Decision.predicted`); a pose returning in that window
recovers without a transition. Attitude and geofence are judged only on a pose no older
than the pose timeout, never on a long prediction. A FAILSAFE does not end by itself when
the pose returns: the descent completes (a `disarm` ends it only once landed).

Arming checks, in order: policy metadata matches vehicle and configuration
(`PolicyMetadata.mismatch`), not TERMINATED, a fresh pose, level (|roll|, |pitch| ≤
arm_level_limit_rad), at rest (speed ≤ LANDED_SPEED_MPS: a vehicle the failsafe left
disarmed while still falling is not re-armed in the air), driver healthy, inside the
geofence; `arming_refusal` names the first that fails.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimation.estimator import StateEstimate
from firmware_py.config import FailsafeAction, RuntimeConfig
from firmware_py.landing import LANDED_ALTITUDE_M, LANDED_SPEED_MPS, Landing
from sim.vehicle import Vehicle
from wire.messages import Command


class Mode(enum.Enum):
    DISARMED = "DISARMED"
    ARMED = "ARMED"
    FLYING = "FLYING"
    FAILSAFE = "FAILSAFE"
    TERMINATED = "TERMINATED"


class Condition(enum.IntFlag):
    """What holds at one step of the supervisor; a rule fires when all of its conditions hold."""

    TERMINATE_COMMAND = enum.auto()
    """A `terminate` is being handled."""
    DISARM_COMMAND = enum.auto()
    """A `disarm` is being handled."""
    ARM_COMMAND = enum.auto()
    """An `arm` is being handled."""
    ARMING_BLOCKED = enum.auto()
    """With an `arm`: an arming check fails (`Supervisor.arming_refusal` names it)."""
    RESET_REQUEST = enum.auto()
    """The operator's `Supervisor.reset()`."""
    POSE_FRESH = enum.auto()
    """The estimate is valid and its pose no older than the pose timeout."""
    POSE_LOST = enum.auto()
    """The estimate is invalid, or its pose older than failsafe_timeout_s."""
    TILTED = enum.auto()
    """|roll| or |pitch| beyond attitude_limit_rad, or not a number (looked at on a fresh pose only)."""
    OUTSIDE_GEOFENCE = enum.auto()
    """The position breaks a bound of the geofence (looked at on a fresh pose only)."""
    SPIN_UP_DONE = enum.auto()
    """spin_up_s have passed since the mode began, and time has moved on since."""
    FAILSAFE_CUT = enum.auto()
    """The configured failsafe cuts the motors (never in a commanded landing: a `disarm` in
    flight, a silent ground station)."""
    DESCENT_DONE = enum.auto()
    """The time of the failsafe is up: failsafe.seconds of a fixed-thrust descent, or
    failsafe.land_timeout_s of a flown landing, since the mode began."""
    LANDED = enum.auto()
    """A fresh pose within LANDED_ALTITUDE_M of the altitude armed at, slower than LANDED_SPEED_MPS."""
    TUMBLED = enum.auto()
    """Fresh poses have shown a tilt beyond tumble.tilt_rad for tumble.tilt_s, or beyond
    tumble.upside_down_rad for tumble.upside_down_s (the Crazyflie's rule; judged on a fresh pose)."""
    POSE_RECOVERED = enum.auto()
    """This FAILSAFE began for a lost pose, and the pose has been fresh for failsafe.resume_after_s
    since (never in a commanded landing; never with resume_after_s null)."""
    GROUND_SILENT = enum.auto()
    """No command, setpoint or heartbeat from the ground station for ground_timeout_s."""
    TOUCHDOWN = enum.auto()
    """The landing's predicted state has rested on the floor for failsafe.touchdown_s."""


class Reason(enum.Enum):
    """Why a rule fires; the value is the template of the transition's reason text."""

    TERMINATE_COMMAND = "terminate command"
    DISARM_COMMAND = "disarm command"
    DISARM_IN_FLIGHT = "disarm command in flight: landing, motors off on the ground"
    LANDED = "landed: motors off"
    ARM_ACCEPTED = "arm command: checks passed"
    ARM_REFUSED = "arm refused: {refusal}"
    TILTED = ("attitude beyond the limit: roll {roll:.3f} rad, pitch {pitch:.3f} rad "
              "(limit {attitude_limit_rad} rad)")
    POSE_LOST_WHILE_ARMED = "pose lost while armed (age {age_s:.3f} s)"
    POSE_LOST = "pose lost for {age_s:.3f} s (limit {failsafe_timeout_s} s)"
    OUTSIDE_GEOFENCE = "outside the geofence ({bound}; at {x:.2f}, {y:.2f}, {z:.2f} m)"
    SPIN_UP_DONE = "spin-up done"
    MOTORS_CUT = "failsafe: motors cut"
    DESCENT_DONE = "failsafe: descent of {descent_s} s done"
    TUMBLED = "tumbled: {tumble}"
    POSE_RECOVERED = "pose back for {resume_after_s} s: flight resumed"
    GROUND_SILENT = "ground station silent for {silent_s:.1f} s (limit {ground_timeout_s} s): landing"
    TOUCHDOWN = "touchdown on the predicted state: motors off"
    RESET = "reset after termination"


@dataclass(frozen=True, slots=True)
class Rule:
    """One row of the table: when every one of `conditions` holds, go to `to` for `reason`."""

    conditions: Condition
    to: Mode
    reason: Reason


_C, _R = Condition, Reason
_TERMINATE = Rule(_C.TERMINATE_COMMAND, Mode.TERMINATED, _R.TERMINATE_COMMAND)
_DISARM = Rule(_C.DISARM_COMMAND, Mode.DISARMED, _R.DISARM_COMMAND)
_DISARM_LANDED = Rule(_C.DISARM_COMMAND | _C.LANDED, Mode.DISARMED, _R.DISARM_COMMAND)
_DISARM_IN_FLIGHT = Rule(_C.DISARM_COMMAND, Mode.FAILSAFE, _R.DISARM_IN_FLIGHT)
_TILT = Rule(_C.POSE_FRESH | _C.TILTED, Mode.TERMINATED, _R.TILTED)
_TUMBLE = Rule(_C.POSE_FRESH | _C.TUMBLED, Mode.TERMINATED, _R.TUMBLED)

RULES: dict[Mode, tuple[Rule, ...]] = {
    Mode.DISARMED: (
        _TERMINATE,
        Rule(_C.ARM_COMMAND | _C.ARMING_BLOCKED, Mode.DISARMED, _R.ARM_REFUSED),
        Rule(_C.ARM_COMMAND, Mode.ARMED, _R.ARM_ACCEPTED),
    ),
    Mode.ARMED: (
        _TERMINATE, _DISARM, _TILT, _TUMBLE,
        Rule(_C.POSE_LOST, Mode.DISARMED, _R.POSE_LOST_WHILE_ARMED),
        Rule(_C.POSE_FRESH | _C.OUTSIDE_GEOFENCE, Mode.DISARMED, _R.OUTSIDE_GEOFENCE),
        Rule(_C.SPIN_UP_DONE, Mode.FLYING, _R.SPIN_UP_DONE),
    ),
    Mode.FLYING: (
        _TERMINATE, _DISARM_LANDED, _DISARM_IN_FLIGHT, _TILT, _TUMBLE,
        Rule(_C.POSE_LOST, Mode.FAILSAFE, _R.POSE_LOST),
        Rule(_C.POSE_FRESH | _C.OUTSIDE_GEOFENCE, Mode.FAILSAFE, _R.OUTSIDE_GEOFENCE),
        Rule(_C.GROUND_SILENT, Mode.FAILSAFE, _R.GROUND_SILENT),
    ),
    Mode.FAILSAFE: (
        _TERMINATE, _DISARM_LANDED, _DISARM_IN_FLIGHT, _TILT, _TUMBLE,
        Rule(_C.LANDED, Mode.DISARMED, _R.LANDED),
        Rule(_C.POSE_RECOVERED, Mode.FLYING, _R.POSE_RECOVERED),
        Rule(_C.FAILSAFE_CUT, Mode.DISARMED, _R.MOTORS_CUT),
        Rule(_C.TOUCHDOWN, Mode.DISARMED, _R.TOUCHDOWN),
        Rule(_C.DESCENT_DONE, Mode.DISARMED, _R.DESCENT_DONE),
    ),
    Mode.TERMINATED: (
        Rule(_C.ARM_COMMAND, Mode.TERMINATED, _R.ARM_REFUSED),
        Rule(_C.RESET_REQUEST, Mode.DISARMED, _R.RESET),
    ),
}
"""Per mode, its rules in priority order: the first whose conditions all hold fires."""


def _first_match(rules: tuple[Rule, ...], conditions: int) -> Rule | None:
    for rule in rules:
        if conditions & rule.conditions == rule.conditions:
            return rule
    return None


def _combinations(mask: int) -> Iterable[int]:
    """Every subset of the bits of `mask`, `mask` itself first and 0 last."""
    subset = mask
    while True:
        yield subset
        if subset == 0:
            return
        subset = (subset - 1) & mask


def _compile(rules: dict[Mode, tuple[Rule, ...]]) -> dict[Mode, tuple[int, dict[int, Rule | None]]]:
    """Per mode: the conditions its rules read, and the rule that fires for each combination
    of them (a tick then costs one lookup, not a walk over the rules)."""
    compiled = {}
    for mode, mode_rules in rules.items():
        reads = 0
        for rule in mode_rules:
            reads |= int(rule.conditions)
        compiled[mode] = (reads, {bits: _first_match(mode_rules, bits) for bits in _combinations(reads)})
    return compiled


_TRANSITIONS = _compile(RULES)


def next_rule(mode: Mode, conditions: int) -> Rule | None:
    """The rule that fires in `mode` when `conditions` (Condition bits) hold, None when the mode
    stays: the first of RULES[mode] whose conditions all hold."""
    reads, answers = _TRANSITIONS[mode]
    return answers[int(conditions) & reads]


# The tick combines plain ints: IntFlag arithmetic costs microseconds a step.
_TERMINATE_COMMAND, _DISARM_COMMAND, _ARM_COMMAND, _ARMING_BLOCKED, _RESET_REQUEST = (
    int(_C.TERMINATE_COMMAND), int(_C.DISARM_COMMAND), int(_C.ARM_COMMAND), int(_C.ARMING_BLOCKED),
    int(_C.RESET_REQUEST))
_POSE_FRESH, _POSE_LOST, _TILTED, _OUTSIDE_GEOFENCE = (
    int(_C.POSE_FRESH), int(_C.POSE_LOST), int(_C.TILTED), int(_C.OUTSIDE_GEOFENCE))
_SPIN_UP_DONE, _FAILSAFE_CUT, _DESCENT_DONE = int(_C.SPIN_UP_DONE), int(_C.FAILSAFE_CUT), int(_C.DESCENT_DONE)
_LANDED, _TUMBLED, _POSE_RECOVERED = int(_C.LANDED), int(_C.TUMBLED), int(_C.POSE_RECOVERED)
_GROUND_SILENT, _TOUCHDOWN = int(_C.GROUND_SILENT), int(_C.TOUCHDOWN)
_COMMAND_CONDITIONS = {Command.TERMINATE: _TERMINATE_COMMAND, Command.DISARM: _DISARM_COMMAND,
                       Command.ARM: _ARM_COMMAND}


SAME_TICK_STOP = "a disarm or terminate in the same tick"
"""The arming refusal of an `arm` that follows a stop within one tick."""


@dataclass(frozen=True, slots=True)
class Transition:
    """One change of mode (or a refused arm: from_mode == to_mode)."""

    t: float
    from_mode: Mode
    to_mode: Mode
    reason: str

    def __str__(self) -> str:
        return f"t={self.t:.3f} s {self.from_mode.name} -> {self.to_mode.name}: {self.reason}"

    def to_dict(self) -> dict[str, Any]:
        return {"t": self.t, "from_mode": self.from_mode.name, "to_mode": self.to_mode.name,
                "mode": self.to_mode.name, "reason": self.reason}


@dataclass(frozen=True, slots=True)
class Decision:
    """What the loop does this tick."""

    mode: Mode
    run_policy: bool
    """Run the policy and write its rotor speeds."""
    predicted: bool
    """The pose is older than the pose timeout: the estimate is a prediction."""
    override: np.ndarray | None
    """Motor commands (4,) to write instead of the policy's (idle, descent); None: the policy's,
    or with motors_off the driver's disarm value."""
    transitions: tuple[Transition, ...]

    @property
    def motors_off(self) -> bool:
        return self.mode is Mode.DISARMED or self.mode is Mode.TERMINATED


def _readonly(values) -> np.ndarray:
    out = np.array(values, dtype=float)
    out.flags.writeable = False
    return out


def _beyond(roll: float, pitch: float, limit: float) -> bool:
    """|roll| or |pitch| beyond `limit`, or not a number."""
    return abs(roll) > limit or abs(pitch) > limit or math.isnan(roll + pitch)


def _tilt(qx: float, qy: float) -> float:
    """`sim.rotations.tilt` of one unit quaternion, on floats: acos(1 − 2(qx² + qy²)) [rad]."""
    c = 1.0 - 2.0 * (qx * qx + qy * qy)
    if c != c:
        return math.nan
    return math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))


def _position(estimate: StateEstimate) -> tuple[float, float, float]:
    position = estimate.position
    return float(position[0]), float(position[1]), float(position[2])


class Supervisor:
    """The mode machine of the module docstring; cheap enough for every tick."""

    def __init__(self, config: RuntimeConfig, vehicle: Vehicle, control_period_s: float,
                 arm_refusal: str | None = None):
        self.config, self.vehicle = config, vehicle
        self.control_period_s = control_period_s
        self.pose_timeout_s = config.pose_timeout_for(control_period_s)
        self.arm_refusal = arm_refusal
        """A reason arming is impossible whatever the state (the policy does not fit)."""
        thrust = config.failsafe.thrust_fraction * vehicle.mass_kg * vehicle.gravity_mps2 / 4.0
        self.idle = _readonly([vehicle.actuator.min] * 4)
        """Motor commands while ARMED."""
        self.descent = _readonly([float(vehicle.actuator.command_for_thrust(np.array(thrust)))] * 4)
        """Motor commands of the descend failsafe: thrust_fraction of the hover thrust."""
        self.mode = Mode.DISARMED
        self.since_s = 0.0
        """When the current mode began."""
        self.rejected_commands = 0
        self.refusals = 0
        self.predicted_ticks = 0
        self.last_refusal: str | None = None
        self.ground_altitude_m: float | None = None
        """The altitude h = −z of the last accepted arm: where the ground is (None before one)."""
        self._commanded_landing = False
        """The current FAILSAFE is a landing asked for (a `disarm` in flight, a silent ground
        station): never cut, never resumed."""
        self._resumable = False
        """The current FAILSAFE began for a lost pose (a returning pose may resume the flight)."""
        self.landing = Landing(vehicle, control_period_s, config.failsafe)
        """The flown landing (`firmware_py.landing`): its belief is kept while flying."""
        self._flies_landing = False
        """The current FAILSAFE flies `landing` (not the fixed-thrust descent)."""
        self._fresh_since_s: float | None = None
        """Since when every tick has had a fresh pose (None: the last tick had none)."""
        self._tilted_since_s: float | None = None
        self._upside_down_since_s: float | None = None
        """Since when fresh poses have shown a tilt beyond tumble.tilt_rad / upside_down_rad."""
        self._tilt_rad = 0.0
        """The tilt of the last fresh pose [rad]."""
        self.heard_s: float | None = None
        """When the ground station was last heard (a command, setpoint or heartbeat; the arm)."""
        self._stopped_this_tick = False
        """A disarm or terminate was handled in this tick (an arm after it is refused)."""
        self.transitions: list[Transition] = []
        """Every transition so far (also handed out, per tick, in the Decision)."""
        self._new: list[Transition] = []
        self._failsafe_cut = _FAILSAFE_CUT if config.failsafe.action is FailsafeAction.CUT else 0
        self._steady = {mode: (self._decision_in(mode, False), self._decision_in(mode, True))
                        for mode in Mode}
        """The Decision of a tick without transitions, per mode and `predicted`: shared, not rebuilt."""
        self._landing_steady = (Decision(Mode.FAILSAFE, False, False, self.landing.command, ()),
                                Decision(Mode.FAILSAFE, False, True, self.landing.command, ()))
        """The same for a FAILSAFE that flies the landing (its override rewritten in place)."""

    # --- conditions (pure: inputs, state, configuration) ------------------------------------

    def arming_refusal(self, estimate: StateEstimate, driver_healthy: bool = True) -> str | None:
        """Why `arm` would be refused now, or None."""
        if self.arm_refusal is not None:
            return str(self.arm_refusal)
        if self.mode is Mode.TERMINATED:
            return "terminated: restart the runtime"
        if not estimate.valid or not estimate.age_s <= self.pose_timeout_s:
            return f"no fresh pose (age {estimate.age_s:.3f} s, limit {self.pose_timeout_s:.3f} s)"
        roll, pitch = float(estimate.euler[0]), float(estimate.euler[1])
        limit = self.config.arm_level_limit_rad
        if abs(roll) > limit or abs(pitch) > limit:
            return f"not level: roll {roll:.3f} rad, pitch {pitch:.3f} rad (limit {limit} rad)"
        speed = float(np.linalg.norm(estimate.velocity_ned))
        if not speed <= LANDED_SPEED_MPS:
            return f"not at rest: moving at {speed:.2f} m/s (limit {LANDED_SPEED_MPS} m/s)"
        if not driver_healthy:
            return "driver not healthy"
        if self._outside(estimate):
            return self._reason_text(Reason.OUTSIDE_GEOFENCE, estimate, estimate.age_s)
        return None

    def _outside(self, estimate: StateEstimate) -> bool:
        return self.config.geofence.violation(*_position(estimate)) is not None

    def conditions(self, now_s: float, estimate: StateEstimate, pose_age_s: float | None = None) -> Condition:
        """The tick's conditions now, the pose's and the clock's (what `update` steps on after
        the commands)."""
        age_s = estimate.age_s if pose_age_s is None else pose_age_s
        return Condition(self._pose_conditions(estimate, age_s) | self._clock_conditions(now_s))

    def _command_conditions(self, command: Command, estimate: StateEstimate,
                            driver_healthy: bool) -> tuple[int, str | None]:
        """The conditions of a step handling `command`, and why arming is blocked (with an arm)."""
        conditions = _COMMAND_CONDITIONS[command]
        refusal = None
        if command is Command.ARM:
            refusal = self.arming_refusal(estimate, driver_healthy)
            if refusal is None and self._stopped_this_tick:
                refusal = SAME_TICK_STOP
        return (conditions if refusal is None else conditions | _ARMING_BLOCKED), refusal

    def _pose_conditions(self, estimate: StateEstimate, age_s: float) -> int:
        """POSE_FRESH, POSE_LOST, and on a fresh pose TILTED, OUTSIDE_GEOFENCE, LANDED, TUMBLED
        (the estimate's numbers read once, as floats)."""
        conditions = 0
        valid = estimate.valid
        if not valid or age_s > self.config.failsafe_timeout_s:
            conditions |= _POSE_LOST
        if valid and age_s <= self.pose_timeout_s:
            conditions |= _POSE_FRESH
            x, y, z = estimate.position.tolist()
            roll, pitch, _ = estimate.euler.tolist()
            if _beyond(roll, pitch, self.config.attitude_limit_rad):
                conditions |= _TILTED
            if self.config.geofence.violation(x, y, z) is not None:
                conditions |= _OUTSIDE_GEOFENCE
            if self._landed_at(z, estimate.velocity_ned):
                conditions |= _LANDED
            if self._tumbled(estimate.t_s):
                conditions |= _TUMBLED
        return conditions

    def _tumbled(self, now_s: float) -> bool:
        """The tumble clocks (kept by `_watch`) have run out."""
        tumble = self.config.tumble
        tilted, upside_down = self._tilted_since_s, self._upside_down_since_s
        return ((tilted is not None and now_s - tilted >= tumble.tilt_s)
                or (upside_down is not None and now_s - upside_down >= tumble.upside_down_s))

    def _landed_at(self, z: float, velocity_ned: np.ndarray) -> bool:
        ground = self.ground_altitude_m
        if ground is None:
            return False
        vn, ve, vd = velocity_ned.tolist()
        speed_sq = vn ** 2 + ve ** 2 + vd ** 2
        low = -z <= ground + LANDED_ALTITUDE_M
        return low and speed_sq <= LANDED_SPEED_MPS ** 2

    def _clock_conditions(self, now_s: float) -> int:
        """SPIN_UP_DONE and DESCENT_DONE from the time in the mode; FAILSAFE_CUT from the
        configuration, except in a commanded landing; TOUCHDOWN from the landing;
        POSE_RECOVERED from the time the pose has been back; GROUND_SILENT from the time the
        ground station was last heard."""
        in_mode_s = now_s - self.since_s
        config = self.config
        conditions = 0 if self._commanded_landing else self._failsafe_cut
        if in_mode_s >= config.spin_up_s and now_s > self.since_s:
            conditions |= _SPIN_UP_DONE
        if in_mode_s >= self._descent_s():
            conditions |= _DESCENT_DONE
        if self._flies_landing and self.landing.touched_down(now_s):
            conditions |= _TOUCHDOWN
        resume_s, fresh_since = config.failsafe.resume_after_s, self._fresh_since_s
        if (self._resumable and resume_s is not None and fresh_since is not None
                and now_s - fresh_since >= resume_s):
            conditions |= _POSE_RECOVERED
        timeout, heard = config.ground_timeout_s, self.heard_s
        if timeout is not None and heard is not None and now_s - heard > timeout:
            conditions |= _GROUND_SILENT
        return conditions

    def _descent_s(self) -> float:
        """How long the current failsafe may last: the landing's bound, or the descent's time."""
        failsafe = self.config.failsafe
        return failsafe.land_timeout_s if self._flies_landing else failsafe.seconds

    def _reason_text(self, reason: Reason, estimate: StateEstimate | None, age_s: float,
                     refusal: str | None = None) -> str:
        """`reason`'s template filled in from this step's inputs."""
        template = reason.value
        if "{" not in template:
            return template
        config = self.config
        x, y, z = _position(estimate)
        silent_s = math.nan if self.heard_s is None else estimate.t_s - self.heard_s
        return template.format(
            refusal=refusal, age_s=age_s, roll=float(estimate.euler[0]), pitch=float(estimate.euler[1]),
            attitude_limit_rad=config.attitude_limit_rad, failsafe_timeout_s=config.failsafe_timeout_s,
            descent_s=self._descent_s(), bound=config.geofence.violation(x, y, z), x=x, y=y, z=z,
            tumble=self._tumble_text(estimate.t_s), resume_after_s=config.failsafe.resume_after_s,
            silent_s=silent_s, ground_timeout_s=config.ground_timeout_s)

    def _tumble_text(self, now_s: float) -> str:
        tumble, tilt_deg = self.config.tumble, math.degrees(self._tilt_rad)
        upside_down = self._upside_down_since_s
        if upside_down is not None and now_s - upside_down >= tumble.upside_down_s:
            return (f"upside down, {tilt_deg:.0f}° of tilt for {now_s - upside_down:.2f} s "
                    f"(limit {math.degrees(tumble.upside_down_rad):.1f}° for {tumble.upside_down_s} s)")
        held = 0.0 if self._tilted_since_s is None else now_s - self._tilted_since_s
        return (f"{tilt_deg:.0f}° of tilt for {held:.2f} s "
                f"(limit {math.degrees(tumble.tilt_rad):.0f}° for {tumble.tilt_s} s)")

    # --- the tick ----------------------------------------------------------------------------

    def update(self, now_s: float, estimate: StateEstimate, commands: Iterable[Command] = (),
               driver_healthy: bool = True, pose_age_s: float | None = None,
               motors: np.ndarray | None = None, ground_heard: bool | None = None) -> Decision:
        """This tick's decision. pose_age_s defaults to the estimate's age; `motors` is the
        command in force since the last tick (the landing's prediction steps with it);
        `ground_heard` whether the ground station spoke this tick (None: the caller does not
        follow the ground station, and no silence is judged)."""
        self._new.clear()
        self._stopped_this_tick = False
        age_s = estimate.age_s if pose_age_s is None else pose_age_s
        if ground_heard is None:
            self.heard_s = None
        elif ground_heard:
            self.heard_s = now_s
        fresh = estimate.valid and age_s <= self.pose_timeout_s
        self._watch(now_s, estimate, fresh)
        for command in commands:
            self._handle(now_s, command, estimate, driver_healthy, age_s)
        pose = self._pose_conditions(estimate, age_s)
        mode = self.mode
        if mode is Mode.FLYING or mode is Mode.FAILSAFE:
            self.landing.track(now_s, estimate, fresh, motors)
            if mode is Mode.FLYING and not pose & (_POSE_FRESH | _POSE_LOST):
                self.predicted_ticks += 1
        self._settle(now_s, pose, estimate, age_s)
        if self.mode is Mode.FAILSAFE and self._flies_landing:
            self.landing.update(now_s)
        return self._decision(predicted=not pose & _POSE_FRESH)

    def _watch(self, now_s: float, estimate: StateEstimate, fresh: bool) -> None:
        """The clocks of this tick's pose: since when it has been fresh, and on a fresh pose
        since when it has been tilted or upside down (a prediction neither starts nor stops them)."""
        if not fresh:
            self._fresh_since_s = None
            return
        if self._fresh_since_s is None:
            self._fresh_since_s = now_s
        _, qx, qy, _ = estimate.quaternion.tolist()
        tilt = _tilt(qx, qy)
        tumble = self.config.tumble
        self._tilt_rad = tilt
        if tilt > tumble.tilt_rad or tilt != tilt:
            if self._tilted_since_s is None:
                self._tilted_since_s = now_s
        else:
            self._tilted_since_s = None
        if tilt > tumble.upside_down_rad:
            if self._upside_down_since_s is None:
                self._upside_down_since_s = now_s
        else:
            self._upside_down_since_s = None

    def _handle(self, now_s: float, command: Any, estimate: StateEstimate, driver_healthy: bool,
                age_s: float) -> None:
        """One command's step on the command's conditions and the pose's (a disarm asks whether
        the vehicle is landed); anything but a Command is counted and changes nothing."""
        if not isinstance(command, Command):
            self.rejected_commands += 1
            return
        conditions, refusal = self._command_conditions(command, estimate, driver_healthy)
        if command is Command.DISARM:
            conditions |= self._pose_conditions(estimate, age_s) & _LANDED
        rule = next_rule(self.mode, conditions)
        if command is not Command.ARM:
            self._stopped_this_tick = True
        if rule is not None:
            self._fire(now_s, rule, self._reason_text(rule.reason, estimate, estimate.age_s, refusal))
            if rule.reason is Reason.ARM_REFUSED:
                self.refusals += 1
                self.last_refusal = refusal
            elif rule.reason is Reason.ARM_ACCEPTED:
                self.ground_altitude_m = -float(estimate.position[2])
                self.landing.set_ground(self.ground_altitude_m)

    def _settle(self, now_s: float, pose: int, estimate: StateEstimate, age_s: float) -> None:
        """Step on the tick's conditions until no rule fires (at most one step per mode)."""
        for _ in RULES:
            rule = next_rule(self.mode, pose | self._clock_conditions(now_s))
            if rule is None:
                return
            self._fire(now_s, rule, self._reason_text(rule.reason, estimate, age_s))

    def _fire(self, now_s: float, rule: Rule, reason: str) -> None:
        """The effects of a rule: the transition recorded; the mode's clock restarted on a change;
        a FAILSAFE told what it is (resumable, commanded, flown or a fixed descent)."""
        transition = Transition(now_s, self.mode, rule.to, reason)
        self._new.append(transition)
        self.transitions.append(transition)
        landing_goes_on = rule.to is self.mode and self._flies_landing
        if rule.to is not self.mode:
            self.mode, self.since_s = rule.to, now_s
            self._commanded_landing = self._resumable = self._flies_landing = False
            if rule.to is Mode.FAILSAFE:
                self._resumable = rule.reason is Reason.POSE_LOST
                self._flies_landing = self.config.failsafe.action is FailsafeAction.LAND
        if rule.reason is Reason.DISARM_IN_FLIGHT or rule.reason is Reason.GROUND_SILENT:
            self._commanded_landing, self._resumable, self._flies_landing = True, False, True
        if self._flies_landing and not landing_goes_on:
            self.landing.begin()

    def _decision_in(self, mode: Mode, predicted: bool, transitions: tuple[Transition, ...] = ()) -> Decision:
        if mode is Mode.FLYING:
            return Decision(mode, True, predicted, None, transitions)
        if mode is Mode.ARMED:
            return Decision(mode, False, predicted, self.idle, transitions)
        if mode is Mode.FAILSAFE:
            override = self.landing.command if self._flies_landing else self.descent
            return Decision(mode, False, predicted, override, transitions)
        return Decision(mode, False, predicted, None, transitions)

    def _decision(self, predicted: bool) -> Decision:
        if self._new:
            return self._decision_in(self.mode, predicted, tuple(self._new))
        if self._flies_landing and self.mode is Mode.FAILSAFE:
            return self._landing_steady[predicted]
        return self._steady[self.mode][predicted]

    def reset(self, now_s: float) -> None:
        """Leave TERMINATED for DISARMED (an operator's explicit act; restarting does the same)."""
        rule = next_rule(self.mode, _RESET_REQUEST)
        if rule is not None:
            self._fire(now_s, rule, self._reason_text(rule.reason, None, math.nan))

    def report(self) -> dict[str, Any]:
        """Plain data for status."""
        return {"mode": self.mode.name, "since_s": self.since_s, "transitions": len(self.transitions),
                "refusals": self.refusals, "last_refusal": self.last_refusal,
                "rejected_commands": self.rejected_commands, "predicted_ticks": self.predicted_ticks,
                "pose_timeout_s": self.pose_timeout_s, "arm_refusal": self.arm_refusal}
