"""The finding of docs/discrepancy-nanobench.md on a real Crazyflie flight (skipped without the data).

The study (bench/discrepancy_nanobench.py, ~25 min) names `inertia` in every fold, with
Ixx, Iyy at the candidate's bound of 5x. What it rests on, checked here in seconds on one
flight: the nominal vehicle's roll and pitch torques make its 1 s open-loop predictions
worse than a vehicle that hardly turns (5x the roll/pitch inertia), by far more than the
scoring's own noise; and the scoring is fair (the nominal re-scored gains nothing).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from discrepancy.analysis import AnalysisConfig
from discrepancy.candidates import Candidate, Param
from discrepancy.residuals import kinematics
from discrepancy.selection import held_out, judge
from discrepancy.shooting import cut_windows, flight_blocks
from discrepancy.tracks import make_tracks
from sim.dynamics import Model
from sim.flightlog import read_log
from sim.importers.nanobench import import_nanobench
from sim.vehicle import bundled_vehicle, load_vehicle

FLIGHT = Path(__file__).resolve().parents[3] / "shared" / "data" / "nanobench" / "B7_oval_medium_rep3.csv"
pytestmark = pytest.mark.skipif(not FLIGHT.exists(), reason=f"no NanoBench data at {FLIGHT}")


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """B7's 1 s windows scored by the nominal Crazyflie, and a gain function for roll/pitch inertia x f."""
    vehicle = load_vehicle(bundled_vehicle("crazyflie21"))
    path = import_nanobench(FLIGHT, vehicle=vehicle).write(tmp_path_factory.mktemp("nb") / "B7.csv")
    config = AnalysisConfig()
    tracks = make_tracks([read_log(path)], Model.from_vehicle(vehicle), config.tracks)
    kins = [kinematics(t, config.smoothing) for t in tracks]
    windows = cut_windows(tracks, kins, flight_blocks(tracks, kins, config.block_s), config.score_window_s)
    nominal = held_out(vehicle, None, None, windows, config.shooting)
    inertia = Candidate("inertia", (Param("ixx", 0, 0, 1, 1), Param("iyy", 0, 0, 1, 1)))
    ixx, iyy, _ = vehicle.inertia_kgm2

    def gain(factor: float) -> float:
        theta = np.tile([factor * ixx, factor * iyy], (2, 1))
        held = held_out(vehicle, inertia, theta, windows, config.shooting, reference=nominal)
        return judge(nominal, held, 2).gain

    return vehicle, windows, nominal, gain, config


def test_the_nominal_crazyflie_is_far_from_the_data_and_rescoring_it_gains_nothing(scored):
    vehicle, windows, nominal, _, config = scored
    assert windows.count >= 25
    assert nominal.rmse()["att_rmse_rad"] > 0.3          # tens of degrees off within 1 s
    again = held_out(vehicle, None, None, windows, config.shooting, reference=nominal)
    assert judge(nominal, again, 0).gain == pytest.approx(0.0, abs=1e-9)


def test_a_vehicle_that_hardly_turns_predicts_a_real_flight_better_than_the_nominal(scored):
    _, _, _, gain, _ = scored
    five, two = gain(5.0), gain(2.0)
    assert five > 0.3, five                               # the study: 0.67-0.84 on the five flights
    assert five > two + 0.2, (two, five)
