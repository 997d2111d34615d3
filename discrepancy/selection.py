"""Scoring candidates on held-out windows, naming the cause, and finding confusions.

Every score window is flown open loop by the nominal model and by each candidate with
the parameters fitted without that window's group (held-out time segments of one log,
or held-out logs); each model gets the window's best start state (the twelve nuisances,
parameters held), so that only the model's prediction differs. From the per-window sums
of squared pose errors (in motion-capture noise units):

- gain = 1 − E_ext / E_nom with E the RMS error over all held-out windows;
- score = n ln(SSE_ext / SSE_nom) + p ln n (n held-out residuals, p parameters): a
  penalised criterion, lower is better, 0 is the nominal model;
- z: mean over windows of ln(SSE_nom / SSE_ext) over its standard error — whether the
  improvement is consistent rather than carried by a few windows.

The cause is the candidate with the lowest score among those whose gain and z pass the
thresholds, else `none`. Candidates whose held-out error is within `confusion_ratio` of
the winner's explain the data about as well: they are reported as confused with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from discrepancy.candidates import Candidate
from discrepancy.shooting import NUISANCES, Problem, ShootingConfig, Windows, fit_nuisances
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class SelectionConfig:
    min_gain: float = 0.01
    """Smallest held-out gain that counts as an improvement (closed-loop noise biases
    fits slightly, and a biased fit improves held-out windows by a few 0.1 %)."""
    min_z: float = 2.0
    """Smallest consistency z of the per-window improvement."""
    confusion_ratio: float = 0.1
    """A candidate whose held-out error is within this fraction of the winner's is confused with it."""


@dataclass
class HeldOut:
    """One model's held-out errors."""

    sse: np.ndarray
    """[W] per window, noise units."""
    pos_sq: np.ndarray
    """[W] sums of squared position errors [m²]."""
    att_sq: np.ndarray
    """[W] sums of squared attitude errors [rad²]."""
    samples: np.ndarray
    """[W] measured poses per window."""
    axis_sq: np.ndarray | None = None
    """[W, 6] sums of squared errors per axis: world x, y, z [m²], then roll, pitch, yaw about the
    measured body axes [rad²]."""
    nuisances: np.ndarray | None = None
    jacobian: np.ndarray | None = None

    def rmse(self) -> dict[str, float]:
        n = max(float(self.samples.sum()), 1.0)
        return {"pos_rmse_m": math.sqrt(self.pos_sq.sum() / n),
                "att_rmse_rad": math.sqrt(self.att_sq.sum() / n)}

    def axis_rmse(self) -> np.ndarray:
        """[6] RMS error per axis over all windows (m, m, m, rad, rad, rad)."""
        n = max(float(self.samples.sum()), 1.0)
        return np.sqrt(self.axis_sq.sum(axis=0) / n)

    def error(self) -> float:
        return math.sqrt(self.sse.sum() / max(6.0 * self.samples.sum(), 1.0))


def held_out(vehicle: Vehicle, candidate: Candidate | None, theta_groups: np.ndarray | None,
             windows: Windows, config: ShootingConfig, reference: HeldOut | None = None) -> HeldOut:
    """Each window flown with the parameters of its own group (fitted without it).

    With a `reference` (the nominal model's), its start states and their Jacobian start
    and drive the nuisance fit: a few plain flights instead of Jacobian flights.
    """
    pset = windows.group if candidate is not None else np.zeros(windows.count, dtype=int)
    if reference is None:
        problem = Problem(vehicle, candidate, windows, pset, config)
        nuis, r, jac = fit_nuisances(problem, theta_groups, iterations=config.heldout_iterations)
    else:
        # Where the reference or this model is far from the noise level, the reference's
        # Jacobian is a poor guide (a large model error bends the trajectories): those
        # windows are fitted from scratch with their own, exactly as the reference was.
        # Not the better of the two: that would give the candidate two tries to the
        # reference's one, and far from the data the start-state fit has many minima.
        # Each window's fit is its own, so the windows where the reference is far skip
        # the reference-driven pass, whose result would be replaced.
        noise_level = 6.0 * windows.mask.sum(axis=1)
        near = np.flatnonzero(reference.sse <= 4.0 * noise_level)
        nuis = np.zeros((windows.count, NUISANCES))
        r = np.zeros((windows.count, 6 * windows.steps))
        jac = np.zeros((windows.count, 6 * windows.steps, NUISANCES))
        if len(near):
            sub = Problem(vehicle, candidate, windows.take(near), pset[near], config)
            nuis[near], r[near], jac[near] = fit_nuisances(
                sub, theta_groups, reference.nuisances[near], iterations=config.heldout_iterations,
                jacobian=reference.jacobian[near])
        own_far = np.zeros(windows.count, dtype=bool)
        own_far[near] = (r[near] ** 2).sum(axis=1) > 4.0 * noise_level[near]
        far = np.flatnonzero(own_far | (reference.sse > 4.0 * noise_level))
        if len(far):
            sub = Problem(vehicle, candidate, windows.take(far), pset[far], config)
            nuis[far], r[far], jac[far] = fit_nuisances(sub, theta_groups,
                                                        iterations=config.heldout_iterations)
    r = r.reshape(windows.count, windows.steps, 6)
    pos = r[..., :3] * config.position_sigma_m
    att = r[..., 3:] * config.attitude_sigma_rad
    axis_sq = np.concatenate([(pos ** 2).sum(axis=1), (att ** 2).sum(axis=1)], axis=1)
    return HeldOut((r ** 2).sum(axis=(1, 2)), (pos ** 2).sum(axis=(1, 2)), (att ** 2).sum(axis=(1, 2)),
                   windows.mask.sum(axis=1), axis_sq, nuis, jac)


@dataclass
class Verdict:
    gain: float
    score: float
    z: float


def judge(nominal: HeldOut, extended: HeldOut, n_params: int) -> Verdict:
    n = max(6.0 * float(nominal.samples.sum()), 1.0)
    gain = 1.0 - extended.error() / nominal.error()
    ratio_total = max(extended.sse.sum(), 1e-300) / max(nominal.sse.sum(), 1e-300)
    score = n * math.log(ratio_total) + n_params * math.log(n)
    ratio = np.log(np.maximum(nominal.sse, 1e-300) / np.maximum(extended.sse, 1e-300))
    spread = float(np.std(ratio, ddof=1)) if len(ratio) > 1 else math.inf
    z = float(np.mean(ratio)) / (spread / math.sqrt(len(ratio))) if spread > 0 else 0.0
    return Verdict(gain, score, z)


def significant(verdict: Verdict, config: SelectionConfig) -> bool:
    return verdict.gain >= config.min_gain and verdict.z >= config.min_z and verdict.score < 0


def confused_with(best: tuple[str, HeldOut], others: list[tuple[str, HeldOut, Verdict]],
                  config: SelectionConfig) -> list[str]:
    """Names of the candidates that explain the held-out data about as well as the best."""
    limit = (1.0 + config.confusion_ratio) * best[1].error()
    return [name for name, held, verdict in others
            if name != best[0] and verdict.gain >= config.min_gain and held.error() <= limit]
