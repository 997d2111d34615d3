"""A learned policy flown inside an envelope, with the PID cascade as the controller that takes over.

The simplex architecture (Seto, Krogh, Sha & Chutinan, "The Simplex Architecture for Safe
Online Control System Upgrades", ACC 1998): a high-performance controller nobody can verify —
here the trained policy — flies while the state stays inside an envelope that a simple,
well-understood controller can recover from; once the state leaves it, the simple controller
takes over for the rest of the flight. The policy leaves the envelope when it meets what it was
not trained for: a motor 30 % weak in a descending transit rolls it past 60° or onto the floor
(the fault campaign, docs/results.md). The PID (`sim.controllers.pid`, the runtime tuning with
its attitude integral against a weak motor's torque) then flies to the same set-point.

The envelope: tilt beyond `tilt_rad`, or a sink rate v above `sink_mps` that braking at
`stop_decel_mps2` could not stop `floor_margin_m` above the altitude the vehicle was armed at
(v² / 2a > height − margin). Once taken over, the PID flies until
the next arming; `recovery` says when and why (status, the run's summary, SITL's report).
"""

from __future__ import annotations

import math

from estimation.estimator import StateEstimate
from firmware_py.config import RecoveryConfig


class RecoveringController:
    """The Controller slot (`firmware_py.loop.Controller`): `primary` (the policy) until the
    estimate leaves the envelope, then `fallback` (the PID) for the rest of the flight."""

    def __init__(self, primary, fallback, config: RecoveryConfig):
        self.primary, self.fallback, self.config = primary, fallback, config
        self.active = primary
        self.name = primary.name
        self.action = primary.action
        self.recovery: dict | None = None
        """None while the policy flies; else {"t_s", "reason", "controller"} of the take-over."""
        self._ground_z: float | None = None
        self._cos_tilt = math.cos(config.tilt_rad)

    @property
    def trim_offset(self):
        return getattr(self.primary, "trim_offset", None)

    def reset(self) -> None:
        """Arming: the policy flies again, the floor is where the vehicle is now."""
        self.primary.reset()
        self.fallback.reset()
        self.active, self.action, self.name = self.primary, self.primary.action, self.primary.name
        self.recovery, self._ground_z = None, None

    def resume(self) -> None:
        self.active.resume()

    def observe(self, estimate: StateEstimate, target) -> None:
        if self.active is self.primary:
            reason = self._outside(estimate)
            if reason is not None:
                self._take_over(estimate, reason)
        self.active.observe(estimate, target)

    def act(self):
        return self.active.act()

    def _outside(self, estimate: StateEstimate) -> str | None:
        """Why the estimate is outside the envelope, or None."""
        if not estimate.valid:
            return None
        qw, qx, qy, qz = estimate.quaternion.tolist()
        z = float(estimate.position[2])
        if self._ground_z is None:
            self._ground_z = z
        cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)       # body z against the vertical
        if cos_tilt < self._cos_tilt:
            tilt = math.degrees(math.acos(max(-1.0, cos_tilt)))
            return f"tilt {tilt:.0f}° beyond {math.degrees(self.config.tilt_rad):.0f}°"
        sink = float(estimate.velocity_ned[2])
        height = self._ground_z - z
        config = self.config
        braking_m = sink * sink / (2.0 * config.stop_decel_mps2)
        if sink > config.sink_mps and braking_m > height - config.floor_margin_m:
            return f"sinking {sink:.2f} m/s {height:.2f} m above the floor"
        return None

    def _take_over(self, estimate: StateEstimate, reason: str) -> None:
        self.fallback.reset()
        self.active, self.action = self.fallback, self.fallback.action
        self.name = f"{self.fallback.name} (recovering from {self.primary.name})"
        self.recovery = {"t_s": float(estimate.t_s), "reason": reason, "controller": self.fallback.name}
