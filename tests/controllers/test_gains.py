"""Discrete-time pole placement of the PD gains (sim.controllers.gains)."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from sim.controllers.gains import closed_loop_matrix, closed_loop_poles, discrete_pd_gains
from sim.controllers.pid import Gains, PIDConfig

PERIOD_S = 0.02
THESIS_IXX = 0.054098


def continuous_poles(omega_n: float, zeta: float) -> list[complex]:
    if zeta >= 1.0:
        root = math.sqrt(zeta * zeta - 1.0)
        return [omega_n * (-zeta + root), omega_n * (-zeta - root)]
    im = math.sqrt(1.0 - zeta * zeta)
    return [omega_n * complex(-zeta, im), omega_n * complex(-zeta, -im)]


def sorted_poles(poles) -> np.ndarray:
    return np.array(sorted((complex(z) for z in poles), key=lambda z: (round(z.real, 9), z.imag)))


def test_closed_loop_matrix_is_one_held_step_of_a_double_integrator():
    kp, kd, t = 30.0, 7.0, PERIOD_S
    x, v = 0.3, -1.2
    acc = kp * (0.0 - x) - kd * v          # held over the period
    exact = np.array([x + v * t + acc * t * t / 2, v + acc * t])
    np.testing.assert_allclose(closed_loop_matrix(kp, kd, t) @ [x, v], exact, rtol=0, atol=1e-15)


@pytest.mark.parametrize("omega_n, zeta", [(1.2, 0.85), (12.0, 0.9), (3.0, 0.5), (20.0, 0.3),
                                           (5.0, 1.6)])
def test_discrete_pd_gains_place_the_closed_loop_poles_at_exp_sT(omega_n, zeta):
    kp, kd = discrete_pd_gains(PERIOD_S, omega_n, zeta)
    wanted = [cmath.exp(s * PERIOD_S) for s in continuous_poles(omega_n, zeta)]
    np.testing.assert_allclose(sorted_poles(closed_loop_poles(kp, kd, PERIOD_S)),
                               sorted_poles(wanted), rtol=0, atol=1e-12)


def test_discrete_pd_gains_place_a_double_pole_for_critical_damping():
    omega_n = 3.0
    kp, kd = discrete_pd_gains(PERIOD_S, omega_n, 1.0)
    wanted = math.exp(-omega_n * PERIOD_S)
    # A double eigenvalue is only determined to about sqrt(machine epsilon); the
    # characteristic polynomial (trace, determinant) is exact.
    a = closed_loop_matrix(kp, kd, PERIOD_S)
    assert np.trace(a) == pytest.approx(2 * wanted, abs=1e-12)
    assert np.linalg.det(a) == pytest.approx(wanted * wanted, abs=1e-12)
    np.testing.assert_allclose(closed_loop_poles(kp, kd, PERIOD_S), [wanted, wanted], atol=1e-6)


def test_the_thesis_attitude_gains_are_unstable_at_the_50_hz_control_period():
    kp, kd = 160.0 / THESIS_IXX, 40.0 / THESIS_IXX        # N m/rad and N m s/rad per unit inertia
    poles = closed_loop_poles(kp, kd, PERIOD_S)
    assert np.abs(poles).max() > 1.0
    # By hand: kd T = 14.788, kp T²/2 = 0.5915, so z² + 13.380 z − 13.197 = 0,
    # z = 0.9225 and z = −14.30 (the module docstring says "z ≈ −13").
    np.testing.assert_allclose(sorted(poles.real), [-14.302, 0.9227], atol=2e-3)
    np.testing.assert_allclose(poles.imag, 0.0)


def test_the_gains_derived_for_the_default_config_are_stable_at_their_period():
    config = PIDConfig()
    gains = Gains.derive(config)
    loops = {
        "position": (gains.pos_kp, gains.pos_kd),
        "roll": (gains.att_kp[0], gains.att_kd[0]),
        "pitch": (gains.att_kp[1], gains.att_kd[1]),
        "yaw": (gains.att_kp[2], gains.att_kd[2]),
    }
    for name, (kp, kd) in loops.items():
        radius = np.abs(closed_loop_poles(kp, kd, config.period_s)).max()
        assert radius < 1.0, f"{name} loop has a pole at |z| = {radius}"
        assert kp > 0 and kd > 0, name
