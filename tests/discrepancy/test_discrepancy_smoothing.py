"""Zero-phase local fits (discrepancy.smoothing): exact on polynomials, gaps, and the kernel identity."""

from __future__ import annotations

import numpy as np
import pytest

from discrepancy.smoothing import local_fit

DT = 0.02


def test_a_cubic_is_recovered_exactly_with_its_derivatives_even_across_lost_frames():
    t = np.arange(200) * DT
    x = 0.3 - 1.2 * t + 0.8 * t ** 2 - 0.25 * t ** 3
    measured = np.ones(200, bool)
    measured[[50, 51, 90, 120, 121, 122]] = False
    fit = local_fit(measured, DT, 7)
    values = np.where(measured, x, np.nan)[:, None]
    inner = fit.valid
    assert inner[10:190].all()
    assert fit.apply(values, 0)[inner, 0] == pytest.approx(x[inner], abs=1e-9)
    assert fit.apply(values, 1)[inner, 0] == pytest.approx((-1.2 + 1.6 * t - 0.75 * t ** 2)[inner], abs=1e-8)
    assert fit.apply(values, 2)[inner, 0] == pytest.approx((1.6 - 1.5 * t)[inner], abs=1e-6)


def test_the_smoothed_acceleration_of_held_accelerations_equals_the_kernel_applied_to_them():
    rng = np.random.default_rng(3)
    n = 300
    acc = rng.normal(size=n)              # constant over each tick
    pos, vel = np.zeros(n), np.zeros(n)
    for k in range(n - 1):
        pos[k + 1] = pos[k] + vel[k] * DT + 0.5 * acc[k] * DT ** 2
        vel[k + 1] = vel[k] + acc[k] * DT
    measured = rng.random(n) > 0.1
    fit = local_fit(measured, DT, 6)
    from_pose = fit.apply(np.where(measured, pos, np.nan)[:, None], 2)[:, 0]
    from_kernel = fit.smooth_ticks(acc[:, None])[:, 0]
    inner = fit.valid & (np.arange(n) > 6) & (np.arange(n) < n - 7)
    assert inner.sum() > 200
    assert from_pose[inner] == pytest.approx(from_kernel[inner], abs=1e-8)


def test_the_fit_has_no_phase_lag_a_sine_keeps_its_timing():
    t = np.arange(500) * DT
    x = np.sin(2 * np.pi * 0.5 * t)
    fit = local_fit(np.ones(500, bool), DT, 7)
    smooth = fit.apply(x[:, None], 0)[:, 0]
    inner = slice(20, 480)
    lag = np.argmax(np.correlate(smooth[inner], x[inner], mode="full")) - (len(x[inner]) - 1)
    assert lag == 0


def test_ticks_without_samples_on_both_sides_are_not_valid():
    measured = np.ones(100, bool)
    measured[40:60] = False
    fit = local_fit(measured, DT, 5)
    assert not fit.valid[45:55].any()
    assert not fit.valid[:2].any() and not fit.valid[-2:].any()
    assert np.all(fit.weights[~fit.valid] == 0)
