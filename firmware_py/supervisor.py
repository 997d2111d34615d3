"""The safety supervisor: the flight mode, and what the motors may do in it.

A plain object: `update(now_s, estimate, commands)` once a tick returns a `Decision` (the
mode, whether the policy runs, a motor override, the transitions of this tick). The rules:

  DISARMED   → ARMED       `arm`, if every arming check passes (else a refusal, below)
  ARMED      → FLYING      after `spin_up_s` at idle (0: on the next tick)
  ARMED      → DISARMED    no pose for failsafe_timeout_s, or outside the geofence
  FLYING     → FAILSAFE    no pose for failsafe_timeout_s, or outside the geofence
  FAILSAFE   → DISARMED    descend: after `failsafe.seconds` of fixed thrust; cut: at once
  any        → DISARMED    `disarm` (from ARMED, FLYING, FAILSAFE)
  any        → TERMINATED  `terminate`, or |roll| or |pitch| beyond attitude_limit_rad
  TERMINATED               stays, motors at the disarm value, until restart (or `reset()`)

Between the pose timeout (default two control periods) and failsafe_timeout_s the policy
flies on the estimator's prediction (`Decision.predicted`); a pose returning in that window
recovers without a transition. Attitude and geofence are judged only on a pose no older
than the pose timeout, never on a long prediction. A FAILSAFE does not end by itself when
the pose returns: the descent completes (the operator may `disarm` sooner).

Arming checks, in order: policy metadata matches vehicle and configuration
(`check_policy_matches`), not TERMINATED, a fresh pose, level (|roll|, |pitch| ≤
arm_level_limit_rad), driver healthy, inside the geofence. A refused `arm` is reported as
a transition from DISARMED to DISARMED whose reason starts with "arm refused", so that the
loop logs and publishes it like any other.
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
from policy.metadata import PolicyMetadataError, PolicyMismatchError, check_expected, parse_metadata
from policy.observation import layout_from_names
from sim.vehicle import Vehicle


class Mode(enum.Enum):
    DISARMED = "DISARMED"
    ARMED = "ARMED"
    FLYING = "FLYING"
    FAILSAFE = "FAILSAFE"
    TERMINATED = "TERMINATED"


COMMANDS = ("arm", "disarm", "terminate")
"""The commands of SPEC §9 (`quad/<body>/command`)."""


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


class PolicyMismatch(str):
    """Why a policy does not fit: the message names the key; `.key` is the key alone."""

    key: str

    def __new__(cls, key: str, message: str) -> PolicyMismatch:
        self = super().__new__(cls, message)
        self.key = key
        return self


def check_policy_matches(metadata: dict[str, Any], vehicle: Vehicle,
                         config: RuntimeConfig) -> PolicyMismatch | None:
    """None when the policy's metadata (parsed, as `Policy.metadata`, or the raw strings) fits
    the vehicle and the configuration; otherwise the first key that differs: vehicle_sha256,
    action_low_rad_s / action_high_rad_s (the vehicle's command range), control_period_s
    (when the configuration fixes one), obs_layout (a layout this runtime can build)."""
    if isinstance(metadata.get("obs_layout"), str):
        try:
            metadata = parse_metadata(metadata)
        except PolicyMetadataError as exc:
            return PolicyMismatch("metadata", f"policy metadata is invalid: {exc}")
    expected: dict[str, Any] = {"vehicle_sha256": vehicle.sha256(),
                                "action_low_rad_s": vehicle.actuator.min,
                                "action_high_rad_s": vehicle.actuator.max}
    if config.control_period_s is not None:
        expected["control_period_s"] = config.control_period_s
    for key, want in expected.items():
        try:
            check_expected(metadata, {key: want}, "policy")
        except PolicyMismatchError as exc:
            return PolicyMismatch(key, str(exc))
    try:
        layout_from_names(",".join(metadata["obs_layout"]))
    except (ValueError, KeyError):
        return PolicyMismatch("obs_layout", f"policy: metadata obs_layout {metadata.get('obs_layout')!r} "
                                            "is no layout this runtime can build")
    return None


def _readonly(values) -> np.ndarray:
    out = np.array(values, dtype=float)
    out.flags.writeable = False
    return out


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
        self.transitions: list[Transition] = []
        """Every transition so far (also handed out, per tick, in the Decision)."""
        self._new: list[Transition] = []

    # --- checks ----------------------------------------------------------------------------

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
        if not driver_healthy:
            return "driver not healthy"
        fence = self._fence(estimate)
        if fence is not None:
            return fence
        return None

    def _fence(self, estimate: StateEstimate) -> str | None:
        x, y, z = (float(v) for v in estimate.position)
        bound = self.config.geofence.violation(x, y, z)
        return None if bound is None else f"outside the geofence ({bound}; at {x:.2f}, {y:.2f}, {z:.2f} m)"

    def _tilted(self, estimate: StateEstimate) -> str | None:
        roll, pitch = float(estimate.euler[0]), float(estimate.euler[1])
        limit = self.config.attitude_limit_rad
        if abs(roll) > limit or abs(pitch) > limit or math.isnan(roll + pitch):
            return (f"attitude beyond the limit: roll {roll:.3f} rad, pitch {pitch:.3f} rad "
                    f"(limit {limit} rad)")
        return None

    # --- the tick --------------------------------------------------------------------------

    def _go(self, now_s: float, mode: Mode, reason: str) -> None:
        transition = Transition(now_s, self.mode, mode, reason)
        self._new.append(transition)
        self.transitions.append(transition)
        if mode is not self.mode:
            self.mode, self.since_s = mode, now_s

    def update(self, now_s: float, estimate: StateEstimate, commands: Iterable[str] = (),
               driver_healthy: bool = True, pose_age_s: float | None = None) -> Decision:
        """This tick's decision. pose_age_s defaults to the estimate's age."""
        self._new = []
        age = estimate.age_s if pose_age_s is None else pose_age_s
        fresh = estimate.valid and age <= self.pose_timeout_s
        for command in commands:
            self._command(now_s, command, estimate, driver_healthy)
        mode = self.mode
        if mode is Mode.ARMED or mode is Mode.FLYING or mode is Mode.FAILSAFE:
            tilted = self._tilted(estimate) if fresh else None
            if tilted is not None:
                self._go(now_s, Mode.TERMINATED, tilted)
            elif mode is Mode.ARMED:
                self._armed(now_s, estimate, fresh, age)
            elif mode is Mode.FLYING:
                self._flying(now_s, estimate, fresh, age)
            if self.mode is Mode.FAILSAFE:
                self._failsafe(now_s)
        return self._decision(fresh)

    def _command(self, now_s: float, command: str, estimate: StateEstimate, driver_healthy: bool) -> None:
        text = command.strip().lower() if isinstance(command, str) else None
        if text not in COMMANDS:
            self.rejected_commands += 1
            return
        if text == "terminate":
            if self.mode is not Mode.TERMINATED:
                self._go(now_s, Mode.TERMINATED, "terminate command")
        elif text == "disarm":
            if self.mode in (Mode.ARMED, Mode.FLYING, Mode.FAILSAFE):
                self._go(now_s, Mode.DISARMED, "disarm command")
        elif self.mode is Mode.DISARMED or self.mode is Mode.TERMINATED:
            refusal = self.arming_refusal(estimate, driver_healthy)
            if refusal is None:
                self._go(now_s, Mode.ARMED, "arm command: checks passed")
            else:
                self.refusals += 1
                self.last_refusal = refusal
                self._go(now_s, self.mode, f"arm refused: {refusal}")

    def _armed(self, now_s: float, estimate: StateEstimate, fresh: bool, age: float) -> None:
        if not estimate.valid or age > self.config.failsafe_timeout_s:
            self._go(now_s, Mode.DISARMED, f"pose lost while armed (age {age:.3f} s)")
            return
        fence = self._fence(estimate) if fresh else None
        if fence is not None:
            self._go(now_s, Mode.DISARMED, fence)
        elif now_s - self.since_s >= self.config.spin_up_s and now_s > self.since_s:
            self._go(now_s, Mode.FLYING, "spin-up done")

    def _flying(self, now_s: float, estimate: StateEstimate, fresh: bool, age: float) -> None:
        if not estimate.valid or age > self.config.failsafe_timeout_s:
            self._go(now_s, Mode.FAILSAFE,
                     f"pose lost for {age:.3f} s (limit {self.config.failsafe_timeout_s} s)")
            return
        if fresh:
            fence = self._fence(estimate)
            if fence is not None:
                self._go(now_s, Mode.FAILSAFE, fence)
        else:
            self.predicted_ticks += 1

    def _failsafe(self, now_s: float) -> None:
        failsafe = self.config.failsafe
        if failsafe.action is FailsafeAction.CUT:
            self._go(now_s, Mode.DISARMED, "failsafe: motors cut")
        elif now_s - self.since_s >= failsafe.seconds:
            self._go(now_s, Mode.DISARMED, f"failsafe: descent of {failsafe.seconds} s done")

    def _decision(self, fresh: bool) -> Decision:
        mode = self.mode
        transitions = tuple(self._new) if self._new else ()
        if mode is Mode.FLYING:
            return Decision(mode, True, not fresh, None, transitions)
        if mode is Mode.ARMED:
            return Decision(mode, False, not fresh, self.idle, transitions)
        if mode is Mode.FAILSAFE:
            return Decision(mode, False, not fresh, self.descent, transitions)
        return Decision(mode, False, not fresh, None, transitions)

    def reset(self, now_s: float) -> None:
        """Leave TERMINATED for DISARMED (an operator's explicit act; restarting does the same)."""
        if self.mode is Mode.TERMINATED:
            self._go(now_s, Mode.DISARMED, "reset after termination")

    def report(self) -> dict[str, Any]:
        """Plain data for status."""
        return {"mode": self.mode.name, "since_s": self.since_s, "transitions": len(self.transitions),
                "refusals": self.refusals, "last_refusal": self.last_refusal,
                "rejected_commands": self.rejected_commands, "predicted_ticks": self.predicted_ticks,
                "pose_timeout_s": self.pose_timeout_s, "arm_refusal": self.arm_refusal}
