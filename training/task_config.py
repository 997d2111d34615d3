"""The configuration of a training task (SPEC §6), one frozen dataclass, recorded whole.

`TaskConfig.for_task(task, **overrides)` gives SPEC §6 exactly, plus whatever is
overridden; every robustness option is off by default. Bounded fields carry their bound
(schema.param), checked at construction. `to_dict()` is plain JSON data for a policy's
metadata (schema.to_plain: enums as their values).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Any

from policy.observation import TargetTrim, layout
from schema import NON_NEGATIVE, POSITIVE, check_fields, param, to_plain
from training.faults import Faults
from training.measurement import ObservationNoise
from training.randomisation import Randomisation
from training.rewards import Reward


class Task(enum.Enum):
    HOVER = "hover"
    """The gyro test rig of thesis §6.4.1: rotation only, position held."""
    POSITION = "position"
    """Free flight to random targets, thesis §6.4.2."""


class FloorContact(enum.Enum):
    """What touching the floor does; SPEC §6's "altitude outside [0, 3]" in a world with a floor."""

    TERMINATE = "terminate"
    """z ≥ 0 ends the episode (the floor carries the vehicle at z = 0, so z > 0 never occurs)."""
    CARRY = "carry"
    """The floor carries the vehicle and the episode goes on (as in evaluation, SPEC §7)."""


@dataclass(frozen=True)
class TaskConfig:
    """Everything that defines a task; off-by-default options for sim-to-real robustness."""

    task: Task = Task.POSITION
    reward: Reward = Reward.TYPE2
    """Reward parameter set (SPEC §6 table)."""
    vehicle: str | None = None
    """Path of a vehicle.yaml; None: the bundled thesis vehicle."""
    layout: str = "spec15"
    """Observation layout name (policy.observation.LAYOUTS)."""
    control_period_s: float = param(0.02, **POSITIVE, unit="s")
    substeps: int = param(1, **POSITIVE)
    """RK4 sub-steps per control period."""
    episode_steps: int = param(5000, **POSITIVE)
    """Episode length; reaching it truncates."""
    target_period_steps: int = param(500, **POSITIVE)
    """A new random target every this many steps (position task)."""
    initial_attitude_rad: float = math.radians(8.0)
    """Initial roll, pitch and yaw each uniform in ±this."""
    start_xy_m: float = 1.0
    """Initial x and y uniform in ±this (position task)."""
    start_z_m: float = -0.02
    """Initial z (position task)."""
    target_xy_m: float = 1.0
    """Target x and y uniform in ±this."""
    target_z_m: tuple[float, float] = (-2.0, -1.0)
    """Target z uniform in this range [m, NED]."""
    hover_position_m: tuple[float, float, float] = (0.0, 0.0, -1.0)
    """Where the hover rig holds the vehicle (and its target)."""
    attitude_limit_rad: float = math.pi / 2
    """|φ|, |θ| or |ψ| above this terminates."""
    xy_limit_m: float = 3.0
    """|x| or |y| above this terminates."""
    altitude_limit_m: float = 3.0
    """z below −this terminates."""
    floor: FloorContact = FloorContact.TERMINATE
    randomisation: Randomisation = field(default_factory=Randomisation)
    noise: ObservationNoise = field(default_factory=ObservationNoise)
    faults: Faults = field(default_factory=Faults)
    """Latency, lost frames, noise scale and gusts drawn per episode (training.faults; off)."""
    estimated_velocities: bool = False
    """Observe velocities and rates differenced from the (noisy, delayed) poses, filtered."""
    runtime_estimator: bool = False
    """Observe what the runtime's estimator (estimation.estimator, default tuning) makes of
    the (noisy, delayed) poses: position, attitude, velocities and rates (overrides
    estimated_velocities)."""
    estimator_prediction: str = param("pose", choices=("pose", "vehicle"))
    """With runtime_estimator: what carries the estimate between poses and across their latency
    (`EstimatorConfig.prediction`): the poses alone, or the (nominal) vehicle model driven by the
    commands sent, as a runtime configured `estimator: {prediction: vehicle}` does."""
    velocity_filter_tau_s: float = param(0.03, **NON_NEGATIVE, unit="s")
    """Time constant of that filter [s]."""
    integral_limit_m_s: float = param(2.0, **POSITIVE, unit="m s")
    """Clip of each component of the position-error integral (layouts with int_err) [m s]."""
    integral_radius_m: float = param(0.0, **NON_NEGATIVE, unit="m")
    """The integral integrates only while ‖Δ‖ ≤ this (conditional integration): the transit
    to a new target leaves it as it was, so near a target it holds the steady-state error
    only, not the wind-up of the last step. 0: always integrate."""
    delta_limit_m: float = param(0.0, **NON_NEGATIVE, unit="m")
    """The observed Δ is shortened to at most this length, its direction kept [m]: a far
    target looks like one this far away, so a waypoint step never asks for more than a
    step of this size does. The reward sees the true distance. 0: off (SPEC §6)."""
    target_trim: TargetTrim = field(default_factory=TargetTrim)
    """The set-point trim the policy is flown with (policy.observation.TargetTrim; off).
    `quad train --trim` keeps it out of the learner's episodes and records it for the
    validation, the evaluation and the runtime."""
    shaping_m: float = param(0.0, **NON_NEGATIVE, unit="1/m")
    """Potential-based shaping for training (Ng, Harada & Russell 1999): the learner gets
    r + γ Φ(s') − Φ(s) with Φ = −shaping_m · ‖target − position‖ [1/m]. It leaves the
    optimal policies of the SPEC reward unchanged but gives a gradient towards the target
    where the SPEC reward is clipped to zero (more than ≈0.3 m away). 0: off (SPEC §6)."""
    shaping_gamma: float = param(0.99, low=0, low_open=True, high=1)
    """The γ of that shaping term: the learner's discount factor."""
    smoothness: float = param(0.0, **NON_NEGATIVE)
    """Training only: the learner also pays smoothness · mean_i(Δa_i²) outside SPEC's max(0, ·).
    Inside the clip the SPEC action-change penalty stops counting once the rest of the
    reward is used up, which is how the thesis' type 1 policy came to switch its motors
    between minimum and maximum. 0: off (SPEC §6); this changes the objective, shaping does not."""

    def __post_init__(self):
        # accept plain strings and mappings, as gymnasium.make(..., reward="type2") passes them
        for name, kind in (("task", Task), ("reward", Reward), ("floor", FloorContact)):
            value = getattr(self, name)
            if not isinstance(value, kind):
                try:
                    object.__setattr__(self, name, kind(value))
                except ValueError:
                    known = ", ".join(m.value for m in kind)
                    raise ValueError(f"{name} = {value!r}: must be one of {known}") from None
        for name, kind in (("randomisation", Randomisation), ("noise", ObservationNoise), ("faults", Faults)):
            value = getattr(self, name)
            if isinstance(value, dict):
                object.__setattr__(self, name, kind(**value))
        object.__setattr__(self, "target_trim", TargetTrim.from_value(self.target_trim))
        layout(self.layout)
        check_fields(self)

    @classmethod
    def for_task(cls, task: Task | str, **overrides: Any) -> TaskConfig:
        """SPEC §6's task `task`, with `overrides` (TaskConfig field names) applied."""
        task = Task(task)
        base = dict(task=task)
        if task is Task.HOVER:
            base.update(reward=Reward.HOVER, episode_steps=500, initial_attitude_rad=math.radians(80.0))
        else:
            base.update(reward=Reward.TYPE2, episode_steps=5000, initial_attitude_rad=math.radians(8.0))
        unknown = set(overrides) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise TypeError(f"unknown task option(s) {', '.join(sorted(unknown))}")
        return cls(**{**base, **overrides})

    def to_dict(self) -> dict[str, Any]:
        """Plain data (enums as their values) for JSON or a policy's metadata."""
        return to_plain(self)
