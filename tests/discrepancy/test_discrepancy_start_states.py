"""The held-out start-state fits: warm-up horizons from scratch, and no pass wasted on far windows.

A model far from the data (a 30 % weak motor flown as the nominal vehicle) is where the fit
from the measured start converges slowly over the whole window, and where a window is fitted
from scratch instead of from the reference's start states.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from discrepancy.analysis import AnalysisConfig
from discrepancy.residuals import kinematics
from discrepancy.selection import held_out
from discrepancy.shooting import Problem, cut_windows, fit_nuisances, flight_blocks
from discrepancy.tracks import make_tracks
from sim.dynamics import Model


@pytest.fixture(scope="module")
def far_windows(synthetic_log, nominal):
    log = synthetic_log("motor_imbalance", {"motor": 2, "k": 0.7}, "square_z_30s", seed=1)
    config = AnalysisConfig()
    tracks = make_tracks([log], Model.from_vehicle(nominal), config.tracks)
    kins = [kinematics(t, config.smoothing) for t in tracks]
    return cut_windows(tracks, kins, flight_blocks(tracks, kins, config.block_s), config.score_window_s)


def _cost(r: np.ndarray) -> float:
    return 0.5 * float((r ** 2).sum())


def test_the_warm_up_horizons_converge_a_far_fit_within_the_whole_window_cap(far_windows, nominal):
    config = AnalysisConfig().shooting
    assert config.warmup_horizons, "the default fit from scratch warms up"
    sets = np.zeros(far_windows.count, dtype=int)
    warm = Problem(nominal, None, far_windows, sets, config)
    cold = Problem(nominal, None, far_windows, sets, dataclasses.replace(config, warmup_horizons=()))
    nuis, r_warm, _ = fit_nuisances(warm, None, iterations=config.heldout_iterations)
    _, r_cold, _ = fit_nuisances(cold, None, iterations=config.heldout_iterations)
    _, r_more, _ = fit_nuisances(warm, None, nuis, iterations=config.heldout_iterations)
    assert _cost(r_cold) > 1.5 * _cost(r_warm)                   # the cap binds without the warm-up
    assert _cost(r_warm) - _cost(r_more) < 1e-3 * _cost(r_warm)   # with it the fit has converged
    assert far_windows.head(7).commands.shape[1] == 7 and far_windows.head(7).count == far_windows.count


def test_a_window_far_for_the_reference_is_fitted_from_scratch_alone(far_windows, nominal, monkeypatch):
    """Its result is exactly the from-scratch fit, and the reference-driven pass (plain flights
    with the reference's Jacobian) flies only the windows where the reference is near."""
    config = AnalysisConfig().shooting
    first = held_out(nominal, None, None, far_windows, config)
    noise_level = 6.0 * far_windows.mask.sum(axis=1)
    far = first.sse > 4.0 * noise_level
    assert far.sum() >= 5
    plain_flights = []
    residuals = Problem.residuals

    def counted(self, theta, nuis):
        plain_flights.append(self.windows.count)
        return residuals(self, theta, nuis)

    monkeypatch.setattr(Problem, "residuals", counted)
    again = held_out(nominal, None, None, far_windows, config, reference=first)
    assert max(plain_flights, default=0) <= int((~far).sum())
    np.testing.assert_array_equal(again.sse[far], first.sse[far])
    np.testing.assert_array_equal(again.nuisances[far], first.nuisances[far])
