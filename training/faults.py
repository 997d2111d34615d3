"""The faults a real flight meets, drawn per episode so that a policy learns to fly through them.

What a motion-capture arena and a real airframe do to the loop (the kinds `quad sitl-campaign`
flies a policy through):

- **latency**: each episode's poses reach the policy `U{0 … latency_ticks_max}` control
  periods late (on top of `ObservationNoise.latency_ticks`), stamped with their measurement
  time as the runtime's estimator gets them;
- **lost frames**: each episode loses each pose with a probability drawn from
  U(0, frame_loss_max); the runtime estimator then predicts, as on the drone;
- **noise**: each episode's motion-capture σ scaled by U(1, noise_scale_max);
- **gusts**: a gust starts with probability gust_rate_per_s · dt per tick, lasts
  U(gust_duration_s) and pushes horizontally with U(gust_force_n) newtons, applied as the
  velocity it adds over each tick (F/m · dt, world frame);
- **motor strength** and **mass** are vehicle draws (`training.randomisation.Randomisation`:
  `motor_gain_range`, `weak_motor_range`, `mass_rel`); `quad train --faults` sets them with
  the rest.

All off by default. "Learning to Fly in Seconds" (Eschmann et al., 2024) trains its Crazyflie
policy with such disturbances and observation delays; the ranges of `faults_for_period` are
those the SITL fault campaign draws (latency 0–150 ms, 10–30 % lost frames, noise ×3, 1–3 N
gusts, a motor 10–30 % weak).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Faults:
    """Per-episode fault ranges; all off by default."""

    latency_ticks_max: int = 0
    """Largest extra latency an episode draws [control periods]."""
    frame_loss_max: float = 0.0
    """Largest probability of a lost pose an episode draws."""
    noise_scale_max: float = 1.0
    """Largest factor on the motion-capture noise σ an episode draws (1: as configured)."""
    gust_rate_per_s: float = 0.0
    """Expected gusts per second of flight (0: none)."""
    gust_force_n: tuple[float, float] = (1.0, 3.0)
    """A gust's horizontal force, uniform in this range [N]."""
    gust_duration_s: tuple[float, float] = (0.2, 1.0)
    """A gust's length, uniform in this range [s]."""

    def __post_init__(self):
        if int(self.latency_ticks_max) != self.latency_ticks_max or self.latency_ticks_max < 0:
            raise ValueError(f"faults.latency_ticks_max = {self.latency_ticks_max!r}: "
                             "must be a whole number >= 0")
        if not 0.0 <= self.frame_loss_max < 1.0:
            raise ValueError(f"faults.frame_loss_max = {self.frame_loss_max!r}: must be in [0, 1)")
        if not (math.isfinite(self.noise_scale_max) and self.noise_scale_max >= 1.0):
            raise ValueError(f"faults.noise_scale_max = {self.noise_scale_max!r}: must be >= 1")
        if not (math.isfinite(self.gust_rate_per_s) and self.gust_rate_per_s >= 0.0):
            raise ValueError(f"faults.gust_rate_per_s = {self.gust_rate_per_s!r}: must be >= 0")
        for name in ("gust_force_n", "gust_duration_s"):
            lo, hi = getattr(self, name)
            if not (0.0 <= lo <= hi and math.isfinite(hi)):
                raise ValueError(f"faults.{name} = {getattr(self, name)!r}: needs 0 <= lo <= hi")
            object.__setattr__(self, name, (float(lo), float(hi)))
        object.__setattr__(self, "latency_ticks_max", int(self.latency_ticks_max))

    @property
    def enabled(self) -> bool:
        return bool(self.latency_ticks_max or self.frame_loss_max or self.noise_scale_max > 1.0
                    or self.gust_rate_per_s)


FAULTS_MOTOR_GAIN_RANGE = (0.95, 1.05)
"""Each motor's strength under `quad train --faults`: ±5 %, unequal motors ..."""
FAULTS_WEAK_MOTOR_RANGE = (0.7, 1.0)
"""... and one of them up to 30 % weak (the fault campaign's weak motor)."""
FAULTS_MASS_REL = 0.1
"""Mass ±10 % under `quad train --faults`."""


def faults_for_period(period_s: float) -> Faults:
    """The fault set of `quad train --faults` at a control period: 0–150 ms of latency, up to
    30 % lost frames, noise up to ×3, a 1–3 N gust every 5 s on average."""
    return Faults(latency_ticks_max=round(0.15 / period_s), frame_loss_max=0.3, noise_scale_max=3.0,
                  gust_rate_per_s=0.2)


@dataclass
class EpisodeFaults:
    """The faults of N vehicles' current episodes, and their gusts in progress (arrays [N])."""

    latency_ticks: np.ndarray
    frame_loss: np.ndarray
    noise_scale: np.ndarray
    gust_left_s: np.ndarray
    gust_acc: np.ndarray
    """[N, 3] the acceleration of the gust in progress, world NED [m/s²]."""

    @classmethod
    def none(cls, n: int) -> EpisodeFaults:
        return cls(np.zeros(n, dtype=int), np.zeros(n), np.ones(n), np.zeros(n), np.zeros((n, 3)))

    def draw(self, i: int, faults: Faults, rng: np.random.Generator) -> dict[str, float]:
        """A new episode's faults for vehicle i; the draws for the record."""
        f = faults
        self.latency_ticks[i] = rng.integers(0, f.latency_ticks_max + 1) if f.latency_ticks_max else 0
        self.frame_loss[i] = rng.uniform(0.0, f.frame_loss_max) if f.frame_loss_max else 0.0
        self.noise_scale[i] = rng.uniform(1.0, f.noise_scale_max) if f.noise_scale_max > 1.0 else 1.0
        self.gust_left_s[i], self.gust_acc[i] = 0.0, 0.0
        return {"faults.latency_ticks": int(self.latency_ticks[i]),
                "faults.frame_loss": float(self.frame_loss[i]),
                "faults.noise_scale": float(self.noise_scale[i])}

    def gusts(self, faults: Faults, mass_kg: np.ndarray, dt: float, uniforms: np.ndarray) -> np.ndarray:
        """Advance every vehicle's gust by one tick; the velocity it adds this tick [N, 3] (world).

        `uniforms` [N, 4]: U(0, 1) draws (start, force, direction, duration) for this tick."""
        active = self.gust_left_s > 0.0
        start = ~active & (uniforms[:, 0] < faults.gust_rate_per_s * dt)
        if start.any():
            lo, hi = faults.gust_force_n
            force = lo + (hi - lo) * uniforms[start, 1]
            heading = 2.0 * math.pi * uniforms[start, 2]
            acc = (force / mass_kg[start])[:, None] * np.stack(
                [np.cos(heading), np.sin(heading), np.zeros_like(heading)], axis=1)
            self.gust_acc[start] = acc
            d_lo, d_hi = faults.gust_duration_s
            self.gust_left_s[start] = d_lo + (d_hi - d_lo) * uniforms[start, 3]
        blowing = self.gust_left_s > 0.0
        out = np.where(blowing[:, None], self.gust_acc * dt, 0.0)
        self.gust_left_s = np.maximum(self.gust_left_s - dt, 0.0)
        return out
