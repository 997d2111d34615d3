"""Equation-error fit of a candidate: its parameters from the force and torque residuals.

Cheap (no simulation, one pass over the ticks per evaluation) and, for effects linear in
their parameters, solved in one Gauss-Newton step: the start that the output-error fit
then refines. Residuals are whitened by the estimator's noise and weighed by a robust
soft-ℓ1 loss so that a glitch in a log does not pull the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from discrepancy.candidates import Candidate
from discrepancy.residuals import Kinematics, equation_residuals
from discrepancy.tracks import Track
from sim.dynamics import Model
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class EquationConfig:
    iterations: int = 8
    f_scale: float = 3.0
    """Whitened residual size where the soft-ℓ1 loss starts to give way."""
    step_tolerance: float = 1e-3
    """Stop when no parameter moves by more than this many of its scales."""


@dataclass
class EquationFit:
    candidate: Candidate
    theta: np.ndarray
    cost: float
    """Robust cost ½ Σ ρ(r²) of the whitened residuals at theta."""
    nominal_cost: float
    samples: int
    standard_error: np.ndarray

    @property
    def improvement(self) -> float:
        """Fraction of the nominal cost explained."""
        return 1.0 - self.cost / self.nominal_cost if self.nominal_cost > 0 else 0.0


def whitened(vehicle: Vehicle, data: list[tuple[Track, Kinematics]],
             masks: list[np.ndarray] | None = None) -> np.ndarray:
    """The residuals of the ticks in `masks` (default: every usable tick), in noise units, as one vector."""
    model = Model.from_vehicle(vehicle)
    masks = masks or [kin.usable for _, kin in data]
    parts = [(equation_residuals(model, track, kin) / kin.sigma)[mask].ravel()
             for (track, kin), mask in zip(data, masks)]
    return np.concatenate(parts)


def _robust(r: np.ndarray, f: float) -> tuple[float, np.ndarray]:
    s = (r / f) ** 2
    return float(f * f * np.sum(np.sqrt(1.0 + s) - 1.0)), 1.0 / np.sqrt(1.0 + s)


def equation_fits(candidate: Candidate, vehicle: Vehicle, data: list[tuple[Track, Kinematics]],
                  train: list[list[np.ndarray]], config: EquationConfig | None = None) -> list[EquationFit]:
    """One robust Gauss-Newton fit per training set (per track tick masks), within the bounds.

    Each evaluation of the residuals covers every usable tick once and serves every set;
    the Jacobian is taken once, at the best start, and reused (exact for the effects that
    are linear in their parameters, a chord method for the others).
    """
    config = config or EquationConfig()
    lower, upper, scale = candidate.lower(), candidate.upper(), candidate.scale()
    usable = [kin.usable for _, kin in data]
    selectors = [np.concatenate([m[u] for m, u in zip(masks, usable)]) for masks in train]

    def residuals(theta: np.ndarray) -> np.ndarray:
        return whitened(candidate.vehicle(vehicle, theta), data).reshape(-1, 6)

    def cost(r: np.ndarray, sel: np.ndarray) -> float:
        return _robust(r[sel].ravel(), config.f_scale)[0]

    nominal = whitened(vehicle, data).reshape(-1, 6)
    starts = [np.array(g, dtype=float) for g in candidate.grid] or [candidate.start()]
    evaluated = [(np.clip(t, lower, upper), residuals(np.clip(t, lower, upper))) for t in starts]
    theta0, r0 = min(evaluated, key=lambda e: sum(cost(e[1], sel) for sel in selectors))
    jac = np.empty(r0.shape + (len(theta0),))
    for i in range(len(theta0)):
        shifted = theta0.copy()
        eps = 1e-3 * scale[i] * (1.0 if shifted[i] + 1e-3 * scale[i] <= upper[i] else -1.0)
        shifted[i] += eps
        jac[..., i] = (residuals(shifted) - r0) / eps
    info_all = np.einsum("nkp,nkq->pq", jac, jac)
    fits = []
    for sel in selectors:
        theta, r = theta0.copy(), r0
        c = cost(r, sel)
        js = jac[sel].reshape(-1, len(theta))
        for _ in range(config.iterations):
            w = _robust(r[sel].ravel(), config.f_scale)[1]
            sw = np.sqrt(w)
            step, *_ = np.linalg.lstsq(js * sw[:, None], -r[sel].ravel() * sw, rcond=None)
            accepted = False
            for shrink in (1.0, 0.5, 0.2):
                trial = np.clip(theta + shrink * step, lower, upper)
                trial_r = residuals(trial)
                trial_c = cost(trial_r, sel)
                if trial_c < c:
                    moved = float(np.max(np.abs(trial - theta) / scale))
                    theta, r, c, accepted = trial, trial_r, trial_c, True
                    break
            if not accepted or moved < config.step_tolerance:
                break
        try:
            info = np.einsum("nkp,nkq->pq", jac[sel], jac[sel])
            se = np.sqrt(np.maximum(np.diag(np.linalg.inv(info)), 0.0))
        except np.linalg.LinAlgError:
            se = np.full(len(theta), np.inf)
        fits.append(EquationFit(candidate, theta, c, cost(nominal, sel), int(sel.sum()), se))
    del info_all
    return fits


def heldout_costs(candidate: Candidate, vehicle: Vehicle, data, fits: list[EquationFit],
                  test: list[list[np.ndarray]], config: EquationConfig | None = None):
    """Robust cost of each fit on its held-out ticks, the nominal's, and the residual count."""
    config = config or EquationConfig()
    usable = [kin.usable for _, kin in data]
    nominal = whitened(vehicle, data).reshape(-1, 6)
    fitted, base, count = 0.0, 0.0, 0
    for fit, masks in zip(fits, test):
        sel = np.concatenate([m[u] for m, u in zip(masks, usable)])
        r = whitened(candidate.vehicle(vehicle, fit.theta), data).reshape(-1, 6)
        fitted += _robust(r[sel].ravel(), config.f_scale)[0]
        base += _robust(nominal[sel].ravel(), config.f_scale)[0]
        count += int(sel.sum()) * 6
    return fitted, base, count


__all__ = ["EquationConfig", "EquationFit", "equation_fits", "heldout_costs", "whitened"]
