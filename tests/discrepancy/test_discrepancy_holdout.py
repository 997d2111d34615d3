"""Test flights (`quad discrepancy --test`): kept out of the fit, scored only by the written vehicle.

Also the fairness of held-out scoring itself: the nominal model re-scored from its own
start states must not look better than itself (it did, by 24 % on real Crazyflie flights,
while the start-state fits were capped at 4 iterations).
"""

from __future__ import annotations

import argparse
import json

import pytest

from discrepancy.analysis import AnalysisConfig
from discrepancy.residuals import kinematics
from discrepancy.selection import held_out, judge
from discrepancy.shooting import cut_windows, flight_blocks
from discrepancy.tracks import make_tracks
from sim.dynamics import Model
from sim.vehicle import bundled_vehicle
from tools.discrepancy_cmd import add_arguments, run

THESIS = str(bundled_vehicle("thesis"))


def quad_discrepancy(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="quad discrepancy")
    add_arguments(parser)
    return run(parser.parse_args(list(argv)))


@pytest.mark.usefixtures("cli_analysed")
def test_a_test_flight_is_scored_by_the_extended_vehicle_fitted_without_it(synthetic_log, tmp_path):
    fitted = synthetic_log("motor_lag", {"tau_s": 0.06}, "square_z_30s", seed=1)
    test = synthetic_log("motor_lag", {"tau_s": 0.06}, "square_z_30s", seed=2)
    out = tmp_path / "fold"
    assert quad_discrepancy(str(fitted.path), "--test", str(test.path), "--vehicle", THESIS,
                            "--out", str(out), "--no-plots") == 0
    report = json.loads((out / "report.json").read_text())
    assert report["cause"] == "motor_lag"
    assert report["logs"] == [str(fitted.path)]
    scored = report["test"]
    assert scored["logs"] == [str(test.path)] and scored["windows"] > 10
    assert scored["gain"] > 0.2 and scored["consistency_z"] > 2.0
    assert scored["extended"]["pos_rmse_m"] < scored["nominal"]["pos_rmse_m"]
    assert "On the test flights" in (out / "summary.md").read_text()


def test_a_flight_that_is_both_fitted_and_tested_is_refused(synthetic_log, tmp_path):
    log = synthetic_log("motor_lag", {"tau_s": 0.06}, "square_z_30s", seed=1)
    with pytest.raises(ValueError, match="both fitted and tested"):
        quad_discrepancy(str(log.path), "--test", str(log.path), "--vehicle", THESIS,
                         "--out", str(tmp_path / "o"), "--no-plots")


def test_the_nominal_rescored_from_its_own_start_states_gains_nothing(synthetic_log, nominal):
    """Far from the noise level (a 30 % weak motor) a capped start-state fit is not converged;
    a candidate started where the nominal stopped would then gain from the iterations alone."""
    log = synthetic_log("motor_imbalance", {"motor": 2, "k": 0.7}, "square_z_30s", seed=1)
    config = AnalysisConfig()
    tracks = make_tracks([log], Model.from_vehicle(nominal), config.tracks)
    kins = [kinematics(t, config.smoothing) for t in tracks]
    windows = cut_windows(tracks, kins, flight_blocks(tracks, kins, config.block_s), config.score_window_s)
    first = held_out(nominal, None, None, windows, config.shooting)
    again = held_out(nominal, None, None, windows, config.shooting, reference=first)
    assert first.error() > 3.0     # far from the noise level, where convergence matters
    assert abs(judge(first, again, 0).gain) < 0.005
