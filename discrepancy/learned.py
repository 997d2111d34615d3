"""What is left after the named causes: the residual per axis, and a learned residual beside it.

The learned residual is ridge regression of the extended model's force and torque residuals
(`residuals.equation_residuals`, world acceleration and body angular acceleration per tick)
on the state and the commands: body velocity, body rates, the gravity direction in the body
frame, the normalised motor commands, the height, and a constant. It is *not a physical
cause*: it says how much of what is left a smooth function of state and commands could still
explain (in the spirit of NeuroBEM and KNODE), and whether the vocabulary misses something
systematic or only noise is left. Its held-out gain is measured as everything else is: fitted
without a held-out group's ticks, scored on them, per axis
1 − RMS(residual − prediction) / RMS(residual).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from discrepancy.residuals import Kinematics, equation_residuals
from discrepancy.shooting import Block
from discrepancy.tracks import Track
from sim import rotations
from sim.dynamics import Model
from sim.state import QUAT, RATE, VEL
from sim.vehicle import Vehicle

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
"""Residual components: world acceleration x, y, z; body angular acceleration about x, y, z."""

FEATURES = ("u", "v", "w", "p", "q", "r", "g_x", "g_y", "g_z", "m1", "m2", "m3", "m4", "height")


@dataclass(frozen=True)
class RidgeConfig:
    alpha: float = 1.0
    """Ridge penalty per tick on the standardised features (a weak prior: the features are few)."""


@dataclass
class LearnedResidual:
    """The ridge fit on all usable ticks and its held-out evidence."""

    gain_by_axis: dict[str, float]
    """Held-out 1 − RMS(residual − prediction) / RMS(residual), per axis."""
    gain: float
    """The same over all axes, in noise units (each axis weighed by its estimator noise)."""
    residual_rms: dict[str, float]
    """RMS of the extended model's residual per axis on the usable ticks (m/s², rad/s²)."""
    coefficients: np.ndarray
    """[len(FEATURES) + 1, 6] on the standardised features, the constant last."""
    ticks: int


def features(model: Model, track: Track, kin: Kinematics) -> np.ndarray:
    """[G, len(FEATURES)] per tick at the mid-tick state."""
    state = kin.mid_state
    rot = rotations.rotation_matrix(state[:, QUAT])
    gravity = rot[:, 2, :]                                    # world down in body axes: Rᵀ e_z
    span = max(model.cmd_max - model.cmd_min, 1e-12)
    cmd = (np.clip(track.command, model.cmd_min, model.cmd_max) - model.cmd_min) / span
    return np.concatenate([state[:, VEL], state[:, RATE], gravity, cmd, -state[:, 2:3]], axis=1)


def _design(x: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    return np.concatenate([(x - mean) / std, np.ones((len(x), 1))], axis=1)


def ridge(x: np.ndarray, y: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(coefficients [F+1, C], feature mean, feature std): ridge on standardised x, constant unpenalised."""
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)
    a = _design(x, mean, std)
    penalty = alpha * len(x) * np.eye(a.shape[1])
    penalty[-1, -1] = 0.0
    return np.linalg.solve(a.T @ a + penalty, a.T @ y), mean, std


def learned_residual(extended: Vehicle, tracks: list[Track], kins: list[Kinematics], blocks: list[Block],
                     config: RidgeConfig = RidgeConfig()) -> LearnedResidual:
    """Ridge of the extended model's residuals on state and commands, scored on held-out groups."""
    model = Model.from_vehicle(extended, period_s=tracks[0].dt)
    xs, ys, sigmas, groups = [], [], [], []
    for i, (track, kin) in enumerate(zip(tracks, kins)):
        group = np.full(track.ticks, -1)
        for b in blocks:
            if b.track == i:
                group[b.start:b.stop] = b.group
        use = kin.usable & (group >= 0)
        xs.append(features(model, track, kin)[use])
        ys.append(equation_residuals(model, track, kin)[use])
        sigmas.append(kin.sigma[use])
        groups.append(group[use])
    x, y, sigma, group = (np.concatenate(v) for v in (xs, ys, sigmas, groups))
    predicted = np.zeros_like(y)
    for g in np.unique(group):
        train, test = group != g, group == g
        coef, mean, std = ridge(x[train], y[train], config.alpha)
        predicted[test] = _design(x[test], mean, std) @ coef
    left = y - predicted
    rms = np.sqrt((y ** 2).mean(axis=0))
    gain_axis = 1.0 - np.sqrt((left ** 2).mean(axis=0)) / np.where(rms > 0, rms, 1.0)
    white, white_left = y / sigma, left / sigma
    gain = 1.0 - float(np.sqrt((white_left ** 2).sum() / max((white ** 2).sum(), 1e-300)))
    coef, _, _ = ridge(x, y, config.alpha)
    return LearnedResidual(dict(zip(AXES, map(float, gain_axis))), gain, dict(zip(AXES, map(float, rms))),
                           coef, len(y))


__all__ = ["AXES", "FEATURES", "LearnedResidual", "RidgeConfig", "features", "learned_residual", "ridge"]
