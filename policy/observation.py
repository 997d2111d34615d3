"""The policy's interface: observation layouts, named slices, the action mapping (SPEC §6).

One spec shared by training and the onboard runtime, so numpy only (no gymnasium,
no torch). A layout is a named tuple of groups; `observe` builds a batch of
observations [N, D] from what is known about the vehicles, in the layout's order:

  spec15              x y z, u v w, φ θ ψ, p q r, Δx Δy Δz      (SPEC §6, thesis eq. 6.1)
  spec15+int_err      … then ix iy iz: ∫Δ dt, clipped (anti-windup)
  spec15+prev_action  … then a1..a4: the action applied at the previous tick
  spec15+int_err+prev_action
  relative            u v w, φ θ ψ, p q r, Δx Δy Δz: spec15 without the absolute position
  relative+int_err    … then ix iy iz
  relative+prev_action  … then a1..a4
  relative+alt+int_err  relative, then z (the altitude alone), then ix iy iz

The `relative` layouts see the target only through Δ: the nominal dynamics do not depend on
where the vehicle is, so a policy that cannot see it either behaves the same at every
altitude and in every corner, including those its training targets did not reach. But it
cannot see the floor either, and a floor contact ends a training episode: `relative+alt`
keeps x and y out and z in (the relative policies measured in docs/results.md hold
14–18 cm above every target).

Δ = target − position, world frame; u v w and p q r in the body frame. Slices come
from `layout.slice("delta")`, never from literal indices.

`ObservationBuilder` is the one stateful builder: training runs it for a batch of vehicles
(`training.fleet.Fleet`), the onboard runtime for one, so both see the same numbers.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from policy.metadata import PolicyMetadata

GROUPS: dict[str, tuple[str, ...]] = {
    "position": ("x", "y", "z"),
    "altitude": ("z",),
    "velocity": ("u", "v", "w"),
    "euler": ("phi", "theta", "psi"),
    "rates": ("p", "q", "r"),
    "delta": ("dx", "dy", "dz"),
    "int_err": ("ix", "iy", "iz"),
    "prev_action": ("a1", "a2", "a3", "a4"),
}
"""Every group an observation may hold, with the names of its values."""

SPEC15 = ("position", "velocity", "euler", "rates", "delta")
RELATIVE = SPEC15[1:]


@dataclass(frozen=True)
class Layout:
    """An ordered choice of groups; its names travel with the policy (SPEC §8 `obs_layout`)."""

    name: str
    groups: tuple[str, ...]
    """Group names of GROUPS, in observation order."""

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for g in self.groups for n in GROUPS[g])

    @property
    def dim(self) -> int:
        return len(self.names)

    def has(self, group: str) -> bool:
        return group in self.groups

    def slice(self, group: str) -> slice:
        """Where `group` sits in an observation; KeyError if the layout lacks it."""
        start = 0
        for g in self.groups:
            if g == group:
                return slice(start, start + len(GROUPS[g]))
            start += len(GROUPS[g])
        raise KeyError(f"layout {self.name!r} has no group {group!r} (it has {', '.join(self.groups)})")

    def obs_layout(self) -> str:
        """The comma-separated names of SPEC §8, e.g. 'x,y,z,u,...,dz'."""
        return ",".join(self.names)


LAYOUTS: dict[str, Layout] = {
    layout.name: layout for layout in (
        Layout("spec15", SPEC15),
        Layout("spec15+int_err", SPEC15 + ("int_err",)),
        Layout("spec15+prev_action", SPEC15 + ("prev_action",)),
        Layout("spec15+int_err+prev_action", SPEC15 + ("int_err", "prev_action")),
        Layout("relative", RELATIVE),
        Layout("relative+int_err", RELATIVE + ("int_err",)),
        Layout("relative+prev_action", RELATIVE + ("prev_action",)),
        Layout("relative+alt", RELATIVE + ("altitude",)),
        Layout("relative+alt+int_err", RELATIVE + ("altitude", "int_err")),
    )
}


def layout(name: str) -> Layout:
    """The layout called `name`; a ValueError lists the known ones."""
    try:
        return LAYOUTS[name]
    except KeyError:
        raise ValueError(f"unknown observation layout {name!r} (known: {', '.join(LAYOUTS)})") from None


def artifact_layout(trained: Layout) -> tuple[Layout, tuple[int, ...]]:
    """The SPEC-based layout a policy trained on `trained` is exported to take, and where each
    trained value sits in it: the smallest `spec15…` layout holding every trained name.

    A `relative` policy ignores x, y, z, but its artifact takes SPEC §6's 15 values and picks
    its twelve inside the graph, so any consumer that builds the SPEC observation can fly it."""
    for candidate in sorted((c for c in LAYOUTS.values() if c.groups[:len(SPEC15)] == SPEC15),
                            key=lambda c: c.dim):
        if set(trained.names) <= set(candidate.names):
            return candidate, tuple(candidate.names.index(n) for n in trained.names)
    raise ValueError(f"no spec15 layout holds every name of {trained.name!r}")


def layout_from_names(obs_layout: str) -> Layout:
    """The layout whose SPEC §8 name string is `obs_layout` (what a policy's metadata carries)."""
    for candidate in LAYOUTS.values():
        if candidate.obs_layout() == obs_layout:
            return candidate
    raise ValueError(f"no known observation layout has the names {obs_layout!r}")


def limit_delta(delta: np.ndarray, limit: float) -> np.ndarray:
    """Δ [N, 3] with every row longer than `limit` shortened to it, direction kept (0: as is).
    Written as the runtime's scalar code computes it, so both give the same bits."""
    if not limit > 0:
        return delta
    norm = np.sqrt(delta[:, 0] * delta[:, 0] + delta[:, 1] * delta[:, 1] + delta[:, 2] * delta[:, 2])
    scale = np.where(norm > limit, limit / np.where(norm > 0, norm, 1.0), 1.0)
    return delta * scale[:, None]


def observe(spec: Layout, position, velocity, euler, rates, target, *,
            int_err=None, prev_action=None, delta_limit: float = 0.0, dtype=np.float32,
            out: np.ndarray | None = None) -> np.ndarray:
    """Observations [N, spec.dim] from arrays [N, 3] (prev_action [N, 4]).

    position, target: world NED [m]; velocity: body (u, v, w) [m/s]; euler: (φ, θ, ψ)
    [rad]; rates: body (p, q, r) [rad/s]; int_err: ∫(target − position) dt [m s];
    prev_action: the last normalised action. The extras are needed only if the layout
    holds them. delta_limit: the observed Δ's length limit (limit_delta; 0: off).
    out: an array [N, spec.dim] to fill and return instead of a new one of `dtype`.
    """
    position = np.atleast_2d(np.asarray(position, dtype=float))
    values = {
        "position": position,
        "altitude": position[:, 2:3],
        "velocity": velocity,
        "euler": euler,
        "rates": rates,
        "delta": limit_delta(np.asarray(target, dtype=float) - position, delta_limit),
        "int_err": int_err,
        "prev_action": prev_action,
    }
    if out is None:
        out = np.empty((position.shape[0], spec.dim), dtype=dtype)
    start = 0
    for group in spec.groups:
        value = values[group]
        if value is None:
            raise ValueError(f"layout {spec.name!r} needs {group!r}")
        stop = start + len(GROUPS[group])
        out[:, start:stop] = value
        start = stop
    return out


def integrate_error(int_err: np.ndarray, delta: np.ndarray, dt: float, limit: float,
                    radius: float = 0.0, gain=1.0) -> np.ndarray:
    """One tick of the position-error integral: clip(∫ + gain Δ dt, ±limit) per axis [m s].

    radius > 0: conditional integration (an anti-windup scheme) — a vehicle whose ‖Δ‖ is
    above `radius` keeps its integral, so the transit to a far target does not wind it up
    and, near the target, the integral holds the steady-state error alone. gain: a number
    or one per axis (the target trim's gains; 1 leaves the bits of Δ dt as they are)."""
    out = np.clip(int_err + gain * delta * dt, -limit, limit)
    if radius > 0:
        far = np.linalg.norm(delta, axis=-1) > radius
        out[far] = int_err[far]
    return out


@dataclass(frozen=True)
class TargetTrim:
    """A slow set-point integrator around the policy (off unless a gain is set).

    The policy is shown the target moved by a trim offset, which integrates what the policy
    leaves of the error: offset ← clip(offset + k ⊙ (target − position) dt, ±limit_m), with
    k = (gain_xy, gain_xy, gain_z) and, with a radius, only while ‖target − position‖ ≤ it
    (the transit to a new waypoint leaves it alone). A learned policy holds a steady offset
    of a few centimetres from the target that its reward hardly sees (12.8 cm, constant over
    every waypoint, for the untrimmed position policy of docs/results.md); a trim slower than
    the policy's own dynamics takes it to zero, as the integrator of a PI loop does, without
    the policy knowing. The learner trains without it; it travels with the policy as metadata
    `target_trim` and the evaluation, the validation and the runtime apply it alike."""

    gain_xy_per_s: float = 0.0
    gain_z_per_s: float = 0.0
    radius_m: float = 0.0
    """Integrate only while ‖Δ‖ ≤ this [m] (0: always)."""
    limit_m: float = 0.3
    """The largest offset per axis [m]."""

    def __post_init__(self):
        for name in ("gain_xy_per_s", "gain_z_per_s", "radius_m", "limit_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"target_trim {name} = {value!r}: must be a number >= 0")
        if not self.limit_m > 0:
            raise ValueError(f"target_trim limit_m = {self.limit_m!r}: must be positive")

    @property
    def enabled(self) -> bool:
        return self.gain_xy_per_s > 0 or self.gain_z_per_s > 0

    @property
    def gains(self) -> np.ndarray:
        return np.array([self.gain_xy_per_s, self.gain_xy_per_s, self.gain_z_per_s])

    def to_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_gains(cls, gains, radius_m: float | None = None, limit_m: float | None = None) -> TargetTrim:
        """From the (xy, z) gains of `--trim` and its optional radius and limit (None: default)."""
        if len(gains) != 2:
            raise ValueError(f"trim must be two gains (xy, z) [1/s], got {gains!r}")
        limit = {} if limit_m is None else {"limit_m": float(limit_m)}
        return cls(float(gains[0]), float(gains[1]), float(radius_m or 0.0), **limit)

    @classmethod
    def from_value(cls, value: Any) -> TargetTrim:
        """From itself, a mapping or its JSON text (a policy's metadata); None or "" is off.
        ValueError names what is wrong."""
        if isinstance(value, cls):
            return value
        if value is None or value == "":
            return cls()
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except ValueError:
                raise ValueError(f"target_trim = {value!r} is not JSON") from None
        if not isinstance(value, dict):
            raise ValueError(f"target_trim = {value!r}: must be a mapping of "
                             f"{', '.join(f.name for f in fields(cls))}")
        unknown = set(value) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"target_trim has unknown key(s) {', '.join(sorted(unknown))}")
        return cls(**value)


def action_to_command(action, low: float, high: float) -> np.ndarray:
    """a ∈ [−1, 1] → low + (a + 1)/2 · (high − low), linearly; a is clipped first (SPEC §6)."""
    a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    return low + (a + 1.0) * (0.5 * (high - low))


def command_to_action(command, low: float, high: float) -> np.ndarray:
    """The inverse of `action_to_command` (not clipped)."""
    return 2.0 * (np.asarray(command, dtype=float) - low) / (high - low) - 1.0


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


class ObservationBuilder:
    """The observations of N vehicles [N, dim] and the state they carry between ticks.

    The state: `trim_offset` (the set-point trim, `TargetTrim`) and `int_err` (the integral of
    Δ to the trimmed target), [N, 3] each, zero after `reset`. Per tick, after the vehicles
    moved, `advance(position, target)` integrates both from this tick's Δ:

        trim_offset ← clip(trim_offset + k ⊙ (target − position) dt, ±limit), while ‖Δ‖ ≤ radius
        int_err     ← clip(int_err + ((target + trim_offset) − position) dt, ±integral_limit),
                      while ‖Δ‖ ≤ integral_radius (if the layout has int_err)

    then `observe(...)` builds the observation with Δ to the trimmed target, shortened to
    `delta_limit_m` (the integral takes the true Δ). Training calls the two itself; the runtime
    calls `update` (one vehicle), which skips `advance` on the first tick after a reset, as a
    training episode's first observation follows no step.

    rig_position: the hover task (a gyro rig): `update` observes the rig's point, zero
    velocity and zero Δ instead of the estimate's position and velocity.
    """

    def __init__(self, spec: str | Sequence[str] | Layout, control_period_s: float, n: int = 1, *,
                 integral_limit_m_s: float = DEFAULT_INTEGRAL_LIMIT_M_S, integral_radius_m: float = 0.0,
                 delta_limit_m: float = 0.0, target_trim: TargetTrim | None = None,
                 rig_position: Sequence[float] | None = None):
        for name, value, ok in (("control_period_s", control_period_s, control_period_s > 0),
                                ("integral_limit_m_s", integral_limit_m_s, integral_limit_m_s > 0),
                                ("delta_limit_m", delta_limit_m, delta_limit_m >= 0),
                                ("integral_radius_m", integral_radius_m, integral_radius_m >= 0)):
            if not ok:
                rule = "positive" if name in ("control_period_s", "integral_limit_m_s") else ">= 0 (0: off)"
                raise ValueError(f"{name} = {value!r}: must be {rule}")
        self.layout = resolve_layout(spec)
        self.control_period_s = float(control_period_s)
        self.integral_limit_m_s = float(integral_limit_m_s)
        self.integral_radius_m = float(integral_radius_m)
        """Integrate only while ‖Δ‖ ≤ this (0: always)."""
        self.delta_limit_m = float(delta_limit_m)
        """The observed Δ's length limit (0: off)."""
        self.target_trim = target_trim or TargetTrim()
        self.rig_position = None if rig_position is None else np.array(rig_position, dtype=float)
        self.n = int(n)
        self.trim_offset = np.zeros((self.n, 3))
        """How far the target the policy is shown lies from the commanded one [m]."""
        self.int_err = np.zeros((self.n, 3))
        """The position-error integral [m s]."""
        self._fresh = True
        self._zero3 = np.zeros((1, 3))
        self._prev = np.zeros((1, 4))

    @classmethod
    def from_metadata(cls, metadata: PolicyMetadata, control_period_s: float | None = None,
                      n: int = 1) -> ObservationBuilder:
        """The builder a policy's metadata asks for (`for_task` of its layout, period — unless
        the runtime runs another —, task, task_config, target_trim and in_graph)."""
        period = control_period_s if control_period_s is not None else metadata.control_period_s
        return cls.for_task(metadata.obs_layout, period, metadata.task, metadata.task_config,
                            metadata.target_trim, metadata.in_graph, n)

    @classmethod
    def for_task(cls, obs_layout: str | Sequence[str], control_period_s: float, task: str,
                 task_config: Mapping[str, Any], target_trim: TargetTrim | None = None,
                 in_graph: Sequence[str] = (), n: int = 1) -> ObservationBuilder:
        """The builder of a policy trained on `task` with `task_config` (a TaskConfig's
        to_dict()): its integral, its Δ limit and `target_trim` unless the graph applies them
        (`in_graph`, SPEC §8 v2) and, for the hover task, the rig."""
        rig = None
        if task == "hover":
            rig = tuple(task_config.get("hover_position_m", DEFAULT_RIG_POSITION))
        limit = float(task_config.get("integral_limit_m_s", DEFAULT_INTEGRAL_LIMIT_M_S))
        cap = float(task_config.get("delta_limit_m", 0.0))
        return cls(obs_layout, control_period_s, n, integral_limit_m_s=limit,
                   integral_radius_m=float(task_config.get("integral_radius_m", 0.0)),
                   delta_limit_m=0.0 if "delta_limit" in in_graph else cap,
                   target_trim=None if "target_trim" in in_graph else target_trim, rig_position=rig)

    def reset(self, index=None) -> None:
        """Vehicles `index` (None: all) start as a training episode starts: no integral, no trim."""
        where = slice(None) if index is None else index
        self.trim_offset[where] = 0.0
        self.int_err[where] = 0.0
        self._fresh = True

    def policy_target(self, target: np.ndarray) -> np.ndarray:
        """The target the policy is shown [N, 3]: `target`, moved by the trim offset if trimmed."""
        return target + self.trim_offset if self.target_trim.enabled else target

    def advance(self, position: np.ndarray, target: np.ndarray) -> None:
        """One tick on: the trim and the integral take Δ of the vehicles' new `position` [N, 3]."""
        trim = self.target_trim
        if trim.enabled:
            self.trim_offset = integrate_error(self.trim_offset, target - position, self.control_period_s,
                                               trim.limit_m, trim.radius_m, trim.gains)
        if self.layout.has("int_err"):
            self.int_err = integrate_error(self.int_err, self.policy_target(target) - position,
                                           self.control_period_s, self.integral_limit_m_s,
                                           self.integral_radius_m)

    def observe(self, position, velocity, euler, rates, target, prev_action=None,
                out: np.ndarray | None = None) -> np.ndarray:
        """Observations [N, dim] float32 in the layout's order (arrays [N, 3]; prev_action [N, 4],
        the action applied at the previous tick, needed only if the layout holds it); into
        `out` [N, dim] when given."""
        return observe(self.layout, position, velocity, euler, rates, self.policy_target(target),
                       int_err=self.int_err, prev_action=prev_action, delta_limit=self.delta_limit_m, out=out)

    def update(self, estimate, target_ned, last_action=None, out: np.ndarray | None = None) -> np.ndarray:
        """The runtime's tick for one vehicle: `advance` (not on the first tick after `reset`),
        then `observe` (into `out` [1, dim] when given: the policy's bound input). estimate:
        position, velocity_body, euler, rates (a StateEstimate); last_action: the action
        applied at the previous tick (clipped to [−1, 1]; None or NaN count as zero, as after a
        reset), read only if the layout holds it."""
        target = np.asarray(target_ned, dtype=float)[None, :3]
        if self.rig_position is None:
            position, velocity = estimate.position[None], estimate.velocity_body[None]
        else:
            position, velocity = self.rig_position[None], self._zero3
            target = position
        if self._fresh:
            self._fresh = False
        else:
            self.advance(position, target)
        previous = None
        if self.layout.has("prev_action"):
            previous = self._prev
            if last_action is None:
                previous[:] = 0.0
            else:
                previous[0] = np.clip(np.nan_to_num(np.asarray(last_action, dtype=float), nan=0.0), -1.0, 1.0)
        return self.observe(position, velocity, estimate.euler[None], estimate.rates[None], target, previous,
                            out=out)
