"""Zero-phase smoothing and differentiation of sampled poses, with gaps.

At every tick a polynomial is fitted by least squares to the measured samples within
±h ticks (centred, so no phase lag; lost frames simply have no sample). Its value, slope
and curvature at the centre are linear in the samples: `LocalFit.weights` holds those
linear maps, so the same smoothing can be applied to anything.

The acceleration estimate is a weighted sum of poses; if the true acceleration is constant
over each tick (commands are held, SPEC §10), it equals Σ_i K_i a_i over the ticks of
the window (the Peano kernel of the estimator). `LocalFit.kernel` gives K, so a model's
predicted accelerations can be smoothed exactly as the measured ones were: the residual
between the two is then free of the smoother's own blur.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LocalFit:
    """Centred local polynomial fits at every tick of a grid."""

    half_width: int
    """h: samples from k − h to k + h are used at tick k."""
    weights: np.ndarray
    """[G, 3, 2h+1] value, first and second derivative at each tick as weights on the samples."""
    kernel: np.ndarray
    """[G, 2h] weights of the second derivative on per-tick constant accelerations of ticks k−h … k+h−1."""
    valid: np.ndarray
    """[G] enough samples on both sides for a trustworthy fit."""

    def neighbours(self, values: np.ndarray) -> np.ndarray:
        """values [G, ...] → [G, 2h+1, ...] (zeros outside the grid)."""
        return windows_of(values, self.half_width, self.half_width + 1)

    def apply(self, values: np.ndarray, order: int) -> np.ndarray:
        """Smoothed value (order 0), slope (1) or curvature (2) of samples [G, C] (NaN = missing)."""
        near = np.nan_to_num(self.neighbours(values))
        return np.einsum("gj,gjc->gc", self.weights[:, order], near)

    def smooth_ticks(self, per_tick: np.ndarray) -> np.ndarray:
        """Per-tick constant accelerations [G, C] seen through the acceleration estimator."""
        h, n = self.half_width, len(per_tick)
        out = np.zeros_like(per_tick, dtype=float)
        for i in range(2 * h):   # tick k − h + i
            shift = i - h
            lo, hi = max(0, -shift), min(n, n - shift)
            out[lo:hi] += self.kernel[lo:hi, i, None] * per_tick[lo + shift:hi + shift]
        return out


def windows_of(values: np.ndarray, before: int, after: int) -> np.ndarray:
    """[G, ...] → [G, before+after, ...]: rows k−before … k+after−1 (zero-padded)."""
    values = np.asarray(values, dtype=float)
    n = len(values)
    pad = np.zeros((before + after,) + values.shape[1:])
    padded = np.concatenate([pad[:before], values, pad[:after]])
    idx = np.arange(n)[:, None] + np.arange(before + after)[None, :]
    return padded[idx]


def _peano(h: int, dt: float) -> np.ndarray:
    """Φ [2h+1, 2h]: displacement at sample offset j from unit acceleration held over tick i."""
    times = np.arange(-h, h + 1) * dt
    starts = np.arange(-h, h) * dt
    phi = np.zeros((2 * h + 1, 2 * h))
    for j, t in enumerate(times):
        lo, hi = min(0.0, t), max(0.0, t)
        a = np.clip(starts, lo, hi)
        b = np.clip(starts + dt, lo, hi)
        phi[j] = np.abs((t - a) ** 2 - (t - b) ** 2) / 2.0
    return phi


def local_fit(measured: np.ndarray, dt: float, half_width: int, degree: int = 3,
              min_each_side: int = 2) -> LocalFit:
    """Weights of centred degree-`degree` fits over ±half_width ticks, where `measured`."""
    h = half_width
    offsets = np.arange(-h, h + 1) * dt
    basis = np.vander(offsets, degree + 1, increasing=True)            # [2h+1, d+1]
    mask = windows_of(measured.astype(float), h, h + 1)                # [G, 2h+1]
    normal = np.einsum("gj,jp,jq->gpq", mask, basis, basis)
    left = mask[:, :h].sum(axis=1)
    right = mask[:, h + 1:].sum(axis=1)
    valid = (left >= min_each_side) & (right >= min_each_side) & (mask.sum(axis=1) >= degree + 3)
    normal[~valid] = np.eye(degree + 1)
    coeffs = np.linalg.solve(normal, np.einsum("jp,gj->gpj", basis, mask))   # [G, d+1, 2h+1]
    weights = np.stack([coeffs[:, 0], coeffs[:, 1], 2.0 * coeffs[:, 2]], axis=1)
    weights[~valid] = 0.0
    kernel = weights[:, 2] @ _peano(h, dt)
    return LocalFit(h, weights, kernel, valid)
