"""Synthetic motor testbench runs with a known truth, to check `sysid.testbench` against.

The bench (SPEC §12, thesis §5.2.1): PWM steps 1100, 1200, …, 2000 µs, 1 s each,
sampled at 50 Hz; the motor starts at rest. What is simulated:

- The ESC's steady PWM→Ω curve, slightly concave between the vehicle's `min` and `max`
  rotor speed: Ω_ss(p) = Ω_min + (Ω_max − Ω_min) (u + κ u (1 − u)), u = (p − 1100) /
  (2000 − 1100), κ = 0.15 (κ < 1 keeps it increasing; κ = 0 is affine).
- A first-order motor, τ dΩ/dt = Ω_ss(p) − Ω (`tau_s`, default 0.05 s), integrated
  exactly on a grid 20× finer than the samples, the PWM switching at the sample times.
- The true thrust ct Ω² and torque cτ Ω² (the vehicle's `rad_s` actuator), each seen
  through a first-order load cell filter (`loadcell_tau_s`, default 0.02 s; 0 = none).
- The tachometer counts revolutions over the last sample period, so it reports the mean
  Ω over that period (lagging by half a period while the speed changes).
- Independent Gaussian noise on Ω, thrust and torque.

The last two make the samples just after an edge inconsistent with F = ct Ω², which is
why the fit drops them. numpy only.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from sim.vehicle import RadSActuator
from sysid.testbench import Bench, make_bench

THESIS_PWM_US = tuple(range(1100, 2001, 100))


@dataclass(frozen=True)
class BenchConfig:
    """How the synthetic run is made (defaults: the thesis bench, realistic noise)."""

    pwm_us: tuple[float, ...] = THESIS_PWM_US
    step_s: float = 1.0
    rate_hz: float = 50.0
    tau_s: float = 0.05
    """Motor time constant [s]."""
    loadcell_tau_s: float = 0.02
    """Load cell filter time constant [s]; 0: the load cells follow at once."""
    curvature: float = 0.15
    """κ of the PWM→Ω curve; 0: affine."""
    noise_thrust_n: float = 0.05
    noise_torque_nm: float = 0.002
    noise_omega_rad_s: float = 2.0
    substeps: int = 20
    seed: int = 0

    def check(self) -> None:
        problems = []
        if len(self.pwm_us) < 2 or any(b <= a for a, b in zip(self.pwm_us, self.pwm_us[1:])):
            problems.append(f"pwm_us must be at least two increasing levels, got {self.pwm_us}")
        for name in ("step_s", "rate_hz"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("tau_s", "loadcell_tau_s", "noise_thrust_n", "noise_torque_nm", "noise_omega_rad_s"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                problems.append(f"{name} must be a non-negative number, got {value}")
        if not 0 <= self.curvature < 1:
            problems.append(f"curvature must be in [0, 1) to keep the PWM→Ω curve increasing, "
                            f"got {self.curvature}")
        if abs(self.step_s * self.rate_hz - round(self.step_s * self.rate_hz)) > 1e-9:
            problems.append("step_s × rate_hz must be a whole number of samples")
        if self.substeps < 1:
            problems.append(f"substeps must be at least 1, got {self.substeps}")
        if problems:
            raise ValueError("; ".join(problems))


def steady_omega(pwm_us, omega_min: float, omega_max: float, pwm_min: float = 1100.0,
                 pwm_max: float = 2000.0, curvature: float = 0.15) -> np.ndarray:
    """The synthetic ESC's settled rotor speed at a PWM command (see the module doc)."""
    u = (np.asarray(pwm_us, dtype=float) - pwm_min) / (pwm_max - pwm_min)
    return omega_min + (omega_max - omega_min) * (u + curvature * u * (1.0 - u))


@dataclass(frozen=True)
class SyntheticBench:
    """A synthetic run and the truth it was made from."""

    bench: Bench
    thrust_coeff: float
    torque_coeff: float
    pwm_us: tuple[float, ...]
    omega_rad_s: tuple[float, ...]
    """The true settled speed at each level."""
    config: BenchConfig = field(default_factory=BenchConfig)

    def truth(self) -> dict:
        """What the sidecar of `quad sysid make-testbench` records."""
        return {"kind": "synthetic_testbench", "thrust_coeff": self.thrust_coeff,
                "torque_coeff": self.torque_coeff,
                "pwm_map": {"command": list(self.pwm_us), "omega_rad_s": list(self.omega_rad_s)},
                "config": asdict(self.config) | {"pwm_us": list(self.config.pwm_us)}}


def make_testbench(actuator: RadSActuator, config: BenchConfig = BenchConfig(),
                   source: str = "<synthetic>") -> SyntheticBench:
    """Simulate the bench for `actuator` (true ct, cτ; PWM→Ω curve between its min and max)."""
    config.check()
    levels = np.asarray(config.pwm_us, dtype=float)
    omega_ss = steady_omega(levels, actuator.min, actuator.max, levels[0], levels[-1], config.curvature)
    per_step = round(config.step_s * config.rate_hz)
    n = per_step * len(levels)
    m = config.substeps
    h = 1.0 / (config.rate_hz * m)
    decay = math.exp(-h / config.tau_s) if config.tau_s > 0 else 0.0
    cell = math.exp(-h / config.loadcell_tau_s) if config.loadcell_tau_s > 0 else 0.0
    ct, cq = actuator.thrust_coeff, actuator.torque_coeff
    omega_true = np.empty(n * m + 1)       # on the fine grid, fine index j at time j·h
    thrust_cell = np.empty(n * m + 1)
    torque_cell = np.empty(n * m + 1)
    w = f = q = 0.0                         # at rest
    omega_true[0], thrust_cell[0], torque_cell[0] = w, f, q
    for j in range(n * m):
        target = omega_ss[min(j // (m * per_step), len(levels) - 1)]
        w = target + (w - target) * decay
        f = ct * w * w + (f - ct * w * w) * cell
        q = cq * w * w + (q - cq * w * w) * cell
        omega_true[j + 1], thrust_cell[j + 1], torque_cell[j + 1] = w, f, q
    k = np.arange(n)
    tach = np.empty(n)                     # mean over the last sample period (trapezoidal rule)
    tach[0] = omega_true[0]
    ends = omega_true[0:(n - 1) * m + 1:m]
    right = omega_true[1:(n - 1) * m + 1].reshape(n - 1, m).sum(axis=1)
    tach[1:] = (right + 0.5 * (ends[:-1] - ends[1:])) / m
    rng = np.random.default_rng(config.seed)
    bench = make_bench(
        t=k / config.rate_hz,
        pwm_us=levels[k // per_step],
        omega_rad_s=tach + rng.normal(0.0, config.noise_omega_rad_s, n),
        thrust_n=thrust_cell[k * m] + rng.normal(0.0, config.noise_thrust_n, n),
        torque_nm=torque_cell[k * m] + rng.normal(0.0, config.noise_torque_nm, n),
        source=source,
    )
    return SyntheticBench(bench=bench, thrust_coeff=ct, torque_coeff=cq,
                          pwm_us=tuple(float(p) for p in levels),
                          omega_rad_s=tuple(float(o) for o in omega_ss), config=config)
