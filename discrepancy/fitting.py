"""Fitting a candidate on the training part of the data, once per held-out group.

Two stages: the equation-error fit (`equation`) on the training ticks gives every
candidate's parameters in closed form or nearly; the output-error fit (`shooting`) on
the training windows refines the promising ones, because in closed-loop data the
commands answer the measurement noise and a regression on differentiated poses is
biased (the PID's torque follows the attitude noise that the angular acceleration is
estimated from). Every held-out group gets its own parameter set, all fitted in one
batched problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from discrepancy.candidates import Candidate
from discrepancy.equation import EquationConfig, EquationFit, equation_fits, heldout_costs
from discrepancy.progress import silent
from discrepancy.residuals import Kinematics
from discrepancy.shooting import Block, OutputFit, Problem, ShootingConfig, Windows, fit_parameters
from discrepancy.tracks import Track
from sim.vehicle import Vehicle


def group_masks(data: list[tuple[Track, Kinematics]], blocks: list[Block], group: int,
                inside: bool) -> list[np.ndarray]:
    """Per track: the usable ticks of blocks in `group` (inside) or in every other group."""
    masks = [np.zeros(track.ticks, bool) for track, _ in data]
    for b in blocks:
        if (b.group == group) == inside:
            masks[b.track][b.start:b.stop] = True
    return [m & kin.usable for m, (_, kin) in zip(masks, data)]


@dataclass
class EquationStage:
    """A candidate's equation-error fits, one per held-out group, and their held-out cost."""

    candidate: Candidate
    fits: list[EquationFit]
    heldout_cost: float
    nominal_heldout_cost: float
    residuals: int
    """Number of held-out scalar residuals."""

    @property
    def theta(self) -> np.ndarray:
        return np.array([f.theta for f in self.fits])

    @property
    def score(self) -> float:
        """Penalised held-out criterion n ln(cost / nominal) + p ln n: below 0 is better than nominal."""
        n = max(self.residuals, 1)
        ratio = max(self.heldout_cost, 1e-300) / max(self.nominal_heldout_cost, 1e-300)
        return n * float(np.log(ratio)) + len(self.candidate.params) * float(np.log(n))


def equation_stage(candidate: Candidate, vehicle: Vehicle, data, blocks: list[Block], groups: int,
                   config: EquationConfig | None = None) -> EquationStage:
    train = [group_masks(data, blocks, g, inside=False) for g in range(groups)]
    test = [group_masks(data, blocks, g, inside=True) for g in range(groups)]
    fits = equation_fits(candidate, vehicle, data, train, config)
    heldout, nominal, count = heldout_costs(candidate, vehicle, data, fits, test, config)
    return EquationStage(candidate, fits, heldout, nominal, count)


def training_pairs(windows: Windows, groups: int) -> tuple[np.ndarray, np.ndarray]:
    """(window index, parameter set) for every window and every set it trains (not its own group)."""
    pairs = [(w, g) for w in range(windows.count) for g in range(groups)
             if g != windows.group[w] or groups == 1]
    idx, sets = (np.array(v, dtype=int) for v in zip(*pairs))
    return idx, sets


def output_stage(candidate: Candidate, vehicle: Vehicle, windows: Windows, groups: int, theta0: np.ndarray,
                 config: ShootingConfig | None = None, progress=silent) -> OutputFit:
    """Output-error fit of one parameter set per held-out group, started at theta0 [groups, P]."""
    idx, sets = training_pairs(windows, groups)
    problem = Problem(vehicle, candidate, windows.take(idx), sets, config or ShootingConfig())
    return fit_parameters(problem, theta0, progress=progress)


def fit_all_data(candidate: Candidate, vehicle: Vehicle, windows: Windows, theta0: np.ndarray,
                 config: ShootingConfig | None = None, progress=silent) -> OutputFit:
    """One parameter set from every window: the parameters that are reported and written."""
    sets = np.zeros(windows.count, dtype=int)
    problem = Problem(vehicle, candidate, windows, sets, config or ShootingConfig())
    return fit_parameters(problem, theta0[None, :], progress=progress)
