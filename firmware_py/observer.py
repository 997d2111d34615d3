"""The policy's input, built from the state estimate exactly as training built it.

Layouts and their group order come from the one observation spec shared with training
(`policy.observation`, numpy only). What training feeds (`training.fleet.Fleet`) and this
builder repeats:

- position, Δ = target − position and the Euler angles in the world frame, u v w and
  p q r in the body frame;
- `int_err`: zero on the first observation after a reset; from then on, before each
  observation, ∫ ← clip(∫ + Δ · dt, ±limit) per axis, with dt the control period and the
  limit the policy's `integral_limit_m_s` (2 m s unless its task_config says otherwise);
  with an `integral_radius_m`, only while ‖Δ‖ ≤ that radius (else the integral holds);
- the observed Δ shortened to the policy's `delta_limit_m` when it has one (the integral
  takes the true Δ);
- a `target_trim` (metadata; policy.observation.TargetTrim): before the integral, the trim
  offset ← clip(offset + k_i · Δ_i · dt, ±limit) per axis, only while ‖Δ‖ ≤ its radius (if
  it has one), then the policy's Δ and integral see the target moved by the offset;
- `prev_action`: the action applied at the previous tick, zero after a reset;
- the hover task (a gyro rig): position held at the rig's point, velocities zero, Δ zero.

`reset()` belongs to arming: the integral, the trim and the previous action start from zero as
they did at the start of every training episode.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from estimation.estimator import StateEstimate
from policy.observation import Layout, TargetTrim, layout, layout_from_names

DEFAULT_INTEGRAL_LIMIT_M_S = 2.0
"""`training.task_config.TaskConfig.integral_limit_m_s`'s default (a test keeps them equal)."""
DEFAULT_RIG_POSITION = (0.0, 0.0, -1.0)
"""`TaskConfig.hover_position_m`'s default: where the hover rig holds the vehicle."""


def resolve_layout(spec: str | Sequence[str] | Layout) -> Layout:
    """A Layout from itself, a layout name ('spec15+int_err'), or SPEC §8 obs_layout names
    (comma-separated, or a sequence as `Policy.obs_layout` holds them)."""
    if isinstance(spec, Layout):
        return spec
    if not isinstance(spec, str):
        return layout_from_names(",".join(spec))
    if "," in spec:
        return layout_from_names(spec)
    return layout(spec)


def _task_config(metadata: dict[str, Any]) -> dict[str, Any]:
    raw = metadata.get("task_config")
    if isinstance(raw, dict):
        return raw
    if isinstance(raw, str):
        try:
            value = json.loads(raw)
        except ValueError:
            return {}
        return value if isinstance(value, dict) else {}
    return {}


class ObservationBuilder:
    """`update` once per policy tick: the observation [1, dim] float32 in the layout's order.

    The returned array is the builder's own buffer, overwritten by the next update (the
    policy copies it into its input); copy it to keep it.
    """

    def __init__(self, spec: str | Sequence[str] | Layout, control_period_s: float,
                 integral_limit_m_s: float = DEFAULT_INTEGRAL_LIMIT_M_S,
                 rig_position: Sequence[float] | None = None, delta_limit_m: float = 0.0,
                 integral_radius_m: float = 0.0, target_trim: TargetTrim | None = None):
        if not control_period_s > 0:
            raise ValueError(f"control_period_s = {control_period_s!r}: must be positive")
        if not integral_limit_m_s > 0:
            raise ValueError(f"integral_limit_m_s = {integral_limit_m_s!r}: must be positive")
        self.layout = resolve_layout(spec)
        self.control_period_s = float(control_period_s)
        self.integral_limit_m_s = float(integral_limit_m_s)
        if not delta_limit_m >= 0:
            raise ValueError(f"delta_limit_m = {delta_limit_m!r}: must be >= 0 (0: off)")
        self.delta_limit_m = float(delta_limit_m)
        if not integral_radius_m >= 0:
            raise ValueError(f"integral_radius_m = {integral_radius_m!r}: must be >= 0 (0: off)")
        self.integral_radius_m = float(integral_radius_m)
        """Integrate only while ‖Δ‖ ≤ this, as in training (TaskConfig.integral_radius_m; 0: always)."""
        """The observed Δ's length limit, as in training (TaskConfig.delta_limit_m; 0: off)."""
        self.rig_position = None if rig_position is None else np.array(rig_position, dtype=float)
        """The hover task: the rig's point, observed instead of the position (velocities zero)."""
        self.target_trim = target_trim or TargetTrim()
        self._trim_gains = [float(k) for k in self.target_trim.gains]
        self.trim_offset = [0.0, 0.0, 0.0]
        """How far the target the policy was last shown lies from the commanded one [m]."""
        self.int_err = np.zeros(3)
        """The position-error integral of the last observation [m s]."""
        self.prev_action = np.zeros(4)
        """The previous action of the last observation."""
        self._integral = [0.0, 0.0, 0.0]
        self._rig = None if rig_position is None else [float(v) for v in rig_position]
        self._buffer = np.zeros((1, self.layout.dim), np.float32)
        self._row = self._buffer[0]
        self._fresh = True

    @classmethod
    def from_metadata(cls, metadata: dict[str, Any],
                      control_period_s: float | None = None) -> ObservationBuilder:
        """The builder a policy's metadata asks for: its obs_layout, its period (unless the
        runtime runs another), its integral limit and, for the hover task, the rig."""
        task_config = _task_config(metadata)
        period = control_period_s if control_period_s is not None else float(metadata["control_period_s"])
        limit = float(task_config.get("integral_limit_m_s", DEFAULT_INTEGRAL_LIMIT_M_S))
        rig = None
        if str(metadata.get("task", "")) == "hover":
            rig = tuple(task_config.get("hover_position_m", DEFAULT_RIG_POSITION))
        return cls(metadata["obs_layout"], period, limit, rig, float(task_config.get("delta_limit_m", 0.0)),
                   float(task_config.get("integral_radius_m", 0.0)),
                   TargetTrim.from_value(metadata.get("target_trim")))

    def reset(self) -> None:
        """Start as a training episode starts: no integral, no trim, no previous action."""
        self.int_err[:] = 0.0
        self.prev_action[:] = 0.0
        self._integral = [0.0, 0.0, 0.0]
        self.trim_offset = [0.0, 0.0, 0.0]
        self._fresh = True

    def _trim(self, delta: list[float], target: list[float], position: list[float]) -> list[float]:
        """Δ to the trimmed target; advances the trim offset (TargetTrim) first. The sums run
        as in training.fleet ((target + offset) − position), so both give the same bits."""
        trim, offset = self.target_trim, self.trim_offset
        norm = math.sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2])
        if not (trim.radius_m > 0 and norm > trim.radius_m):
            gains, limit, dt = self._trim_gains, trim.limit_m, self.control_period_s
            for i in range(3):
                offset[i] = min(max(offset[i] + gains[i] * delta[i] * dt, -limit), limit)
        return [(target[i] + offset[i]) - position[i] for i in range(3)]

    def update(self, estimate: StateEstimate, target_ned, last_action=None) -> np.ndarray:
        """The observation for this tick. last_action: the action applied at the previous
        tick (clipped to [−1, 1]; None or NaN count as zero, as after a reset)."""
        if self.rig_position is None:
            position, velocity = estimate.position.tolist(), estimate.velocity_body.tolist()
            delta = [float(target_ned[0]) - position[0], float(target_ned[1]) - position[1],
                     float(target_ned[2]) - position[2]]
            if self.target_trim.enabled and not self._fresh:
                delta = self._trim(delta, [float(v) for v in target_ned[:3]], position)
        else:
            position, velocity, delta = self._rig, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        integral = self._integral
        norm = math.sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2])
        radius = self.integral_radius_m
        if self._fresh:
            self._fresh = False
        elif radius > 0 and norm > radius:
            pass            # conditional integration: far from the target the integral holds
        else:
            limit, dt = self.integral_limit_m_s, self.control_period_s
            for i in range(3):
                integral[i] = min(max(integral[i] + delta[i] * dt, -limit), limit)
        cap = self.delta_limit_m
        if cap > 0:         # after the integral, which integrates the true error (as training)
            if norm > cap:
                scale = cap / norm
                delta = [delta[0] * scale, delta[1] * scale, delta[2] * scale]
        if last_action is None:
            previous = [0.0, 0.0, 0.0, 0.0]
        else:
            previous = [min(max(a, -1.0), 1.0) if a == a else 0.0 for a in np.asarray(last_action).tolist()]
        parts = {"position": position, "altitude": position[2:3], "velocity": velocity,
                 "euler": estimate.euler.tolist(),
                 "rates": estimate.rates.tolist(), "delta": delta, "int_err": integral,
                 "prev_action": previous}
        values: list[float] = []
        for group in self.layout.groups:
            values += parts[group]
        self._row[:] = values
        self.int_err[:] = integral
        self.prev_action[:] = previous
        return self._buffer

