"""Figures of a testbench fit, after thesis figures 5.2 (thrust and torque vs Ω²) and 5.3
(PWM vs rotor speed). matplotlib (Agg) is imported only when a figure is drawn."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.plots import pyplot, save_figure
from sysid.testbench import LineFit, TestbenchFit


def _coefficient_plot(fit: TestbenchFit, y: np.ndarray, line: LineFit, symbol: str, unit: str,
                      quantity: str, path, title: str) -> Path:
    plt = pyplot()
    used = fit.used_mask
    x = fit.bench.omega_rad_s ** 2
    fig, (ax, res) = plt.subplots(2, 1, figsize=(8, 7), sharex=True, height_ratios=(3, 1))
    ax.plot(x[~used], y[~used], "x", color="0.6", markersize=4, label="settling (dropped)")
    ax.plot(x[used], y[used], ".", color="C0", markersize=3, label="settled samples")
    grid = np.linspace(0.0, x.max() * 1.02, 50)
    ax.plot(grid, line.estimate * grid, color="C3",
            label=f"{symbol} = {line.estimate:.4e} ± {line.standard_error:.1e} {unit}/(rad/s)², "
                  f"R² {line.r_squared:.4f}")
    ax.set_ylabel(f"{quantity} [{unit}]")
    ax.legend(loc="upper left", fontsize=8)
    res.plot(x[used], y[used] - line.estimate * x[used], ".", color="C0", markersize=3)
    res.axhline(0.0, color="C3")
    res.set_ylabel(f"residual [{unit}]")
    res.set_xlabel("Ω² [(rad/s)²]")
    return save_figure(plt, fig, (ax, res), path, title)


def plot_thrust(fit: TestbenchFit, path, title: str = "") -> Path:
    """Thrust against Ω² with the fitted line and its residuals (thesis fig. 5.2, left)."""
    return _coefficient_plot(fit, fit.bench.thrust_n, fit.thrust, "ct", "N", "thrust", path,
                             title or "thrust vs Ω²")


def plot_torque(fit: TestbenchFit, path, title: str = "") -> Path:
    """Torque against Ω² with the fitted line and its residuals (thesis fig. 5.2, right)."""
    return _coefficient_plot(fit, fit.bench.torque_nm, fit.torque, "cτ", "N m", "torque", path,
                             title or "torque vs Ω²")


def plot_pwm_map(fit: TestbenchFit, path, title: str = "") -> Path:
    """Rotor speed against the PWM command: samples, step means, the calibration (thesis fig. 5.3)."""
    plt = pyplot()
    used = fit.used_mask
    b = fit.bench
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.plot(b.pwm_us[~used], b.omega_rad_s[~used], "x", color="0.6", markersize=4, label="settling (dropped)")
    ax.plot(b.pwm_us[used], b.omega_rad_s[used], ".", color="C0", markersize=3, label="settled samples")
    steps = [s for s in fit.steps if s.used]
    ax.errorbar([s.pwm_us for s in steps], [s.omega_mean for s in steps],
                yerr=[s.omega_std for s in steps], fmt="o", color="C1", capsize=3, label="step mean ± σ")
    ax.plot(fit.pwm_map.command, fit.pwm_map.omega_rad_s, "-", color="C3", label="motor_calibration.yaml")
    ax.set_xlabel("PWM command [µs]")
    ax.set_ylabel("rotor speed Ω [rad/s]")
    ax.legend(loc="upper left", fontsize=8)
    return save_figure(plt, fig, (ax,), path, title or "PWM vs rotor speed")
