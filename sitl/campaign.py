"""A fault campaign's maths: each flight's faults drawn from its seed, and whether it survived.

`sample_plan(seed, trajectory, flight_s, ranges)` is a pure function: the same seed always
gives the same `FlightPlan`, a tuple of `sitl.simulator.Fault`s (the simulator's one
injection path) and a noise scale. Each fault kind hits a flight with `ranges.probability`
(at least one always does), at a random moment of its trajectory time; a share of the
dropouts starts just after a waypoint change, while the vehicle is moving (mid-transit).

`survival(truth)` judges a flight from the simulator's true state (OUT/truth.csv): it
survived when it never tilted beyond SURVIVAL_TILT_RAD and never met the floor faster than
SURVIVAL_IMPACT_MPS once armed. A flight that lands on its failsafe and waits there has
survived; whether it also completed the trajectory is the SITL report's `end_reason`.
`sitl.campaign_run` flies the plans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim import rotations
from sim.trajectories import Trajectory
from sitl.simulator import Fault

SURVIVAL_TILT_RAD = math.radians(60.0)
"""Beyond this tilt a flight is lost (the Crazyflie supervisor's tumble angle)."""
SURVIVAL_IMPACT_MPS = 1.0
"""Meeting the floor faster than this breaks a vehicle [m/s]."""
GRAVITY_MPS2 = 9.81

KINDS = ("dropout", "latency", "loss", "weak_motor", "gust", "garbage", "spoof", "noise")
"""What may hit a campaign flight: the simulator's fault kinds and `noise` (pose noise × scale)."""
_PLAN_STREAM = 0xFA17
"""Keeps the plan's random stream apart from the simulator's, which the same seed drives."""


@dataclass(frozen=True)
class FaultRanges:
    """What a campaign flight's faults are drawn from; each (low, high) pair is uniform."""

    probability: float = 0.35
    """The chance that each kind hits a flight (one kind is drawn when none did)."""
    dropout_s: tuple[float, float] = (0.1, 1.5)
    """How long the pose is lost [s]."""
    mid_transit: float = 0.5
    """The share of dropouts that start within transit_s after a waypoint change."""
    transit_s: tuple[float, float] = (0.1, 1.0)
    """When a mid-transit dropout starts, after the waypoint change [s]."""
    latency_s: tuple[float, float] = (0.05, 0.2)
    """A latency spike's extra delay [s]."""
    latency_duration_s: tuple[float, float] = (0.5, 2.0)
    loss_fraction: tuple[float, float] = (0.1, 0.3)
    """The share of frames lost at random while `loss` lasts."""
    loss_duration_s: tuple[float, float] = (2.0, 8.0)
    weak_factor: tuple[float, float] = (0.7, 0.9)
    """A weak motor's thrust and torque factor (10–30 % weak), from its start to the end."""
    gust_n: tuple[float, float] = (1.0, 3.0)
    """A gust's force [N], horizontal, in a random direction."""
    gust_duration_s: tuple[float, float] = (0.5, 3.0)
    forged_fraction: tuple[float, float] = (0.2, 0.5)
    """The share of frames replaced by garbage or spoofed ones while the burst lasts."""
    forged_duration_s: tuple[float, float] = (1.0, 3.0)
    noise_scale: float = 3.0
    """`noise`: the pose noise's standard deviations times this, the whole flight."""
    margin_s: float = 0.5
    """Faults start no earlier than this after arming, and this before the end [s]."""

    def __post_init__(self):
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"probability must be in [0, 1], got {self.probability}")
        for name in ("dropout_s", "transit_s", "latency_s", "latency_duration_s", "loss_fraction",
                     "loss_duration_s", "weak_factor", "gust_n", "gust_duration_s",
                     "forged_fraction", "forged_duration_s"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and 0.0 <= low <= high):
                raise ValueError(f"{name} must be finite with 0 <= low <= high, got {(low, high)}")


@dataclass(frozen=True)
class FlightPlan:
    """The faults of one campaign flight."""

    seed: int
    """Drew this plan; also seeds the simulator's noise and losses."""
    faults: tuple[Fault, ...]
    """For the simulator, in trajectory time."""
    noise_scale: float = 1.0
    """The pose noise's standard deviations times this."""
    mid_transit: bool = False
    """Whether the dropout (if any) starts just after a waypoint change."""

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kinds that hit the flight, in KINDS' order."""
        present = {f.kind for f in self.faults} | ({"noise"} if self.noise_scale != 1.0 else set())
        return tuple(k for k in KINDS if k in present)

    def describe(self) -> str:
        """The faults in words, e.g. 'dropout 0.83 s at 4.21 s (mid-transit); gust 2.1 N …'."""
        words = [_describe(f, self.mid_transit) for f in self.faults]
        if self.noise_scale != 1.0:
            words.append(f"pose noise x{self.noise_scale:g}")
        return "; ".join(words)


def _describe(fault: Fault, mid_transit: bool) -> str:
    window = f"at {fault.start_s:.2f} s" if math.isinf(fault.duration_s) else \
        f"{fault.duration_s:.2f} s at {fault.start_s:.2f} s"
    if fault.kind == "dropout":
        return f"dropout {window}" + (" (mid-transit)" if mid_transit else "")
    if fault.kind == "latency":
        return f"latency {fault.value * 1e3:.0f} ms for {window}"
    if fault.kind == "weak_motor":
        return f"motor {fault.motor} {100 * (1 - fault.value):.0f} % weak {window}"
    if fault.kind == "gust":
        return f"gust {fault.value:.1f} N towards {math.degrees(fault.heading_rad):.0f} deg for {window}"
    return f"{fault.kind} {100 * fault.value:.0f} % of frames for {window}"


def _start(rng: np.random.Generator, flight_s: float, ranges: FaultRanges) -> float:
    return float(rng.uniform(ranges.margin_s, max(ranges.margin_s, flight_s - ranges.margin_s)))


def sample_plan(seed: int, trajectory: Trajectory, flight_s: float,
                ranges: FaultRanges = FaultRanges()) -> FlightPlan:
    """The faults of flight `seed` over `flight_s` seconds of `trajectory` (pure)."""
    if not (math.isfinite(flight_s) and flight_s > 0):
        raise ValueError(f"flight_s must be a finite positive number of seconds, got {flight_s}")
    rng = np.random.default_rng([int(seed), _PLAN_STREAM])
    hit = [kind for kind in KINDS if rng.random() < ranges.probability]
    if not hit:
        hit = [KINDS[int(rng.integers(len(KINDS)))]]
    faults, noise_scale, mid_transit = [], 1.0, False
    changes = [i * trajectory.segment_s for i in range(1, len(trajectory.waypoints))
               if i * trajectory.segment_s < flight_s - ranges.margin_s]
    for kind in hit:
        start = _start(rng, flight_s, ranges)
        if kind == "dropout":
            mid_transit = bool(changes) and rng.random() < ranges.mid_transit
            if mid_transit:
                start = changes[int(rng.integers(len(changes)))] + float(rng.uniform(*ranges.transit_s))
            faults.append(Fault("dropout", start, float(rng.uniform(*ranges.dropout_s))))
        elif kind == "latency":
            faults.append(Fault("latency", start, float(rng.uniform(*ranges.latency_duration_s)),
                                value=float(rng.uniform(*ranges.latency_s))))
        elif kind == "loss":
            faults.append(Fault("loss", start, float(rng.uniform(*ranges.loss_duration_s)),
                                value=float(rng.uniform(*ranges.loss_fraction))))
        elif kind == "weak_motor":
            faults.append(Fault("weak_motor", start, value=float(rng.uniform(*ranges.weak_factor)),
                                motor=int(rng.integers(1, 5))))
        elif kind == "gust":
            faults.append(Fault("gust", start, float(rng.uniform(*ranges.gust_duration_s)),
                                value=float(rng.uniform(*ranges.gust_n)),
                                heading_rad=float(rng.uniform(-math.pi, math.pi))))
        elif kind in ("garbage", "spoof"):
            faults.append(Fault(kind, start, float(rng.uniform(*ranges.forged_duration_s)),
                                value=float(rng.uniform(*ranges.forged_fraction))))
        else:
            noise_scale = ranges.noise_scale
    return FlightPlan(int(seed), tuple(faults), noise_scale, mid_transit)


# --- judging a flight -----------------------------------------------------------------------

def down_velocity(quaternion: np.ndarray, body_velocity: np.ndarray) -> np.ndarray:
    """The world-frame downward speed [m/s] [N] of body velocities (u, v, w) [N, 3]."""
    world = np.einsum("nij,nj->ni", rotations.rotation_matrix(quaternion), body_velocity)
    return world[:, 2]


def floor_impacts(t: np.ndarray, z: np.ndarray, v_down: np.ndarray,
                  armed: np.ndarray) -> list[tuple[int, float]]:
    """Every meeting with the floor (z = 0, NED) while `armed`: (its frame, the speed [m/s]).

    The frames come every control period, the floor contact (`sim.dynamics.floor_contact`)
    between two of them; from the last airborne frame (height h, downward speed v, its
    acceleration a from the frame before) the speed at the floor is √(v² + 2·max(a, 0)·h),
    never less than v."""
    z, v_down = np.asarray(z, dtype=float), np.asarray(v_down, dtype=float)
    out = []
    for k in np.flatnonzero((z[1:] >= 0.0) & (z[:-1] < 0.0) & np.asarray(armed)[1:]) + 1:
        v = max(float(v_down[k - 1]), 0.0)
        a = 0.0 if k < 2 else (v_down[k - 1] - v_down[k - 2]) / max(t[k - 1] - t[k - 2], 1e-9)
        h = -float(z[k - 1])
        out.append((int(k), math.sqrt(v * v + 2.0 * max(float(a), 0.0) * h)))
    return out


def floor_impact_mps(t: np.ndarray, z: np.ndarray, v_down: np.ndarray, armed: np.ndarray) -> float:
    """The fastest the vehicle met the floor while `armed` [m/s]; 0 if it never did."""
    return max((speed for _, speed in floor_impacts(t, z, v_down, armed)), default=0.0)


def survival(truth) -> dict:
    """{survived, max_tilt_deg, max_impact_mps, lost_at_s} from a SITL truth log
    (sim.flightlog.read_log), its frames from arming on (tau ≥ 0); lost_at_s is the trajectory
    time of the first frame beyond the tilt or of the first hard impact (None: survived)."""
    tau = truth["tau"]
    armed = np.isfinite(tau) & (tau >= 0)
    tilt = np.where(armed, rotations.tilt(truth.quaternion), 0.0)
    max_tilt = float(tilt.max()) if tilt.size else 0.0
    v_down = down_velocity(truth.quaternion, truth.stack(("u", "v", "w")))
    impacts = floor_impacts(truth.t, truth["z"], v_down, armed)
    impact = max((speed for _, speed in impacts), default=0.0)
    lost = [k for k, speed in impacts if speed > SURVIVAL_IMPACT_MPS]
    lost += list(np.flatnonzero(tilt > SURVIVAL_TILT_RAD)[:1])
    return {"survived": not lost, "max_tilt_deg": math.degrees(max_tilt), "max_impact_mps": impact,
            "lost_at_s": float(tau[min(lost)]) if lost else None}


def active_kinds(plan: FlightPlan, tau_s: float, lead_s: float = 1.0) -> tuple[str, ...]:
    """The kinds of `plan` acting within `lead_s` before trajectory time `tau_s` (a weak motor
    from its start on, noise all flight): the suspects of a flight lost at `tau_s`."""
    acting = {f.kind for f in plan.faults
              if f.start_s <= tau_s and f.start_s + f.duration_s >= tau_s - lead_s}
    if plan.noise_scale != 1.0:
        acting.add("noise")
    return tuple(k for k in KINDS if k in acting)
