"""Gains that are stable at the control rate, by pole placement in discrete time.

The thesis tuned its PD gains in continuous time (§5.3). At a 50 Hz zero-order hold
its attitude gains (Kp 160, Kd 40 N m per rad, rad/s on Ixx = 0.054 kg m²) put a
closed-loop pole at z ≈ −14.3: the derivative term alone, Kd·T/I ≈ 15, exceeds the
limit of 2 that a sampled rate loop tolerates. Here each axis is modelled as what the
controller really drives — a double integrator under a held acceleration — and the
gains are solved so that its two discrete poles land where a chosen natural frequency
and damping would put them: z = exp(s T), s = ω_n(−ζ ± j√(1−ζ²)).
"""

from __future__ import annotations

import cmath
import math

import numpy as np


def closed_loop_matrix(kp: float, kd: float, period_s: float) -> np.ndarray:
    """Sampled double integrator under a = kp·(ref − x) − kd·ẋ, held for one period."""
    t = period_s
    return np.array([[1 - kp * t * t / 2, t - kd * t * t / 2], [-kp * t, 1 - kd * t]])


def closed_loop_poles(kp: float, kd: float, period_s: float) -> np.ndarray:
    return np.linalg.eigvals(closed_loop_matrix(kp, kd, period_s))


def discrete_pd_gains(period_s: float, omega_n: float, zeta: float) -> tuple[float, float]:
    """(kp [1/s²], kd [1/s]) placing both discrete poles at exp(s T) of the given ω_n, ζ.

    The characteristic polynomial of `closed_loop_matrix` is
    z² − (2 − kd T − kp T²/2) z + (1 − kd T + kp T²/2); matching it with
    (z − z1)(z − z2) gives kp = (1 − Σ + Π)/T² and kd = (3 − Σ − Π)/(2T).
    """
    t = period_s
    s = omega_n * complex(-zeta, math.sqrt(max(1.0 - zeta * zeta, 0.0)))
    s2 = omega_n * complex(-zeta, -math.sqrt(max(1.0 - zeta * zeta, 0.0)))
    if zeta > 1.0:
        root = math.sqrt(zeta * zeta - 1.0)
        s, s2 = omega_n * (-zeta + root), omega_n * (-zeta - root)
    z1, z2 = cmath.exp(s * t), cmath.exp(s2 * t)
    total, product = (z1 + z2).real, (z1 * z2).real
    return (1 - total + product) / (t * t), (3 - total - product) / (2 * t)
