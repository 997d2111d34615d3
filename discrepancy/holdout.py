"""Test flights: logs kept out of the whole analysis, scored only by the final extended model.

Given several logs the analysis holds each out in turn to choose the cause, but the
parameters it reports are then refitted on all of them, so its own gain is not measured
on a flight the written vehicle has never seen. A test flight is: it is used neither to
fit nor to choose, and only the nominal and the extended vehicle fly its 1 s windows
(each from its best start state, as in `selection`), giving the gain on new data —
what a user who flies the extended simulator next will see.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from discrepancy.residuals import kinematics
from discrepancy.selection import HeldOut, Verdict, held_out, judge
from discrepancy.shooting import Windows, cut_windows, flight_blocks
from discrepancy.tracks import log_period, make_track
from sim.dynamics import Model
from sim.flightlog import FlightLog

if TYPE_CHECKING:
    from discrepancy.analysis import Analysis


@dataclass
class HoldoutResult:
    """The nominal and the extended vehicle on the test flights."""

    logs: list[str]
    windows: Windows
    nominal: HeldOut
    extended: HeldOut
    verdict: Verdict
    """gain = 1 − E_extended / E_nominal on the test windows; z its consistency over them."""


def holdout_windows(analysis: Analysis, logs: list[FlightLog]) -> Windows:
    """The score windows of `logs`, on the analysis' grid and with its floor clearance."""
    config, dt = analysis.config, analysis.tracks[0].dt
    fitted = {str(log.path) for log in analysis.logs}
    for log in logs:
        if str(log.path) in fitted:
            raise ValueError(f"{log.path}: is both fitted and tested; a test flight must be a new one")
        period = log_period(log)
        if abs(period - dt) > config.tracks.period_tolerance * dt:
            raise ValueError(f"{log.path}: control period {period:.4g} s differs from the fitted logs' "
                             f"{dt:.4g} s; test on logs of the same rate")
    model = Model.from_vehicle(analysis.vehicle)
    tracks = [make_track(log, model, dt, config.tracks) for log in logs]
    kins = [kinematics(t, config.smoothing) for t in tracks]
    blocks = flight_blocks(tracks, kins, config.block_s)
    return cut_windows(tracks, kins, blocks, config.score_window_s)


def score_holdout(analysis: Analysis, logs: list[FlightLog]) -> HoldoutResult:
    """Nominal against extended vehicle on flights the analysis never saw."""
    windows = holdout_windows(analysis, logs)
    shooting = analysis.config.shooting
    nominal = held_out(analysis.vehicle, None, None, windows, shooting)
    if analysis.winner is None:
        extended = nominal
    else:
        extended = held_out(analysis.extended, None, None, windows, shooting, reference=nominal)
    n_params = sum(len(c.standard_errors) for c in analysis.causes)
    return HoldoutResult([str(log.path) for log in logs], windows, nominal, extended,
                      judge(nominal, extended, n_params))


__all__ = ["HoldoutResult", "score_holdout", "holdout_windows"]
