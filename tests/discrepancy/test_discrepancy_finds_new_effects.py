"""The four effects of SPEC §5's second round, each hidden alone, are named and fitted.

As test_discrepancy_finds_hidden_effects: the thesis vehicle with one effect, flown closed
loop by the PID baseline designed for the nominal vehicle, with motion-capture noise
(0.5 mm, 0.2°) and 5 % lost frames; the tool sees the log and the nominal vehicle and
searches the whole vocabulary, and names the effect and nothing beside it; square_z
compressed to 30 s (the second magnitude of each, on the fast translations of `dash`, is
bench/discrepancy_sweep.py --second). Gains are checked to 15 % of their deviation from 1,
the others to 15 % of their value (a zero to 15 % of the largest).
"""

from __future__ import annotations

import pytest

from discrepancy.analysis import analyse
from discrepancy.candidates import flat_params

CASES = {
    "motor_gains": ("motor_gains", {"k": [1.04, 0.95, 1.0, 0.97]}, "square_z_30s"),
    "torque_bias": ("torque_bias", {"tx_nm": 0.03, "ty_nm": -0.02, "tz_nm": 0.0}, "square_z_30s"),
    "motor_delay": ("motor_delay", {"delay_s": 0.04}, "square_z_30s"),
    "mocap_misalignment": ("mocap_misalignment", {"roll_rad": 0.03, "pitch_rad": -0.02, "yaw_rad": 0.0},
                           "square_z_30s"),
}
"""The second magnitude of each, on `dash`, is bench/discrepancy_sweep.py --second."""


@pytest.fixture(scope="module")
def analyses(synthetic_log, nominal):
    return {name: analyse([synthetic_log(effect, params, plan)], nominal)
            for name, (effect, params, plan) in CASES.items()}


@pytest.mark.parametrize("name", list(CASES))
def test_a_new_effect_hidden_alone_is_named_and_fitted_within_15_percent(analyses, name):
    effect, params, _ = CASES[name]
    result = analyses[name]
    assert result.cause == effect, [(r.candidate.label, round(r.verdict.gain, 4)) for r in result.results]
    assert result.cause_names == [effect], [(c.effect, round(c.gain_increment, 4)) for c in result.causes]
    true, found = flat_params(params), flat_params(result.winner.params)
    largest = max(abs(v) for v in true.values())
    for key, value in true.items():
        tolerance = 0.15 * (abs(value) if value else largest)
        assert abs(found[key] - value) <= tolerance, (key, found[key], value)
    assert result.winner.verdict.gain > 0.05 and not result.winner.proxy
    held, nominal = result.winner.held.rmse(), result.nominal.rmse()
    assert held["pos_rmse_m"] < nominal["pos_rmse_m"] and held["att_rmse_rad"] <= nominal["att_rmse_rad"]


def test_the_delay_and_the_lag_are_told_apart(analyses):
    """A dead time is not a first-order lag: the lag is scored, and loses."""
    scores = {r.candidate.effect: r.verdict.score for r in analyses["motor_delay"].results}
    assert scores["motor_delay"] < scores["motor_lag"] < 0


def test_a_misaligned_frame_is_reported_as_confused_with_a_push_at_constant_heading(analyses):
    """At a constant heading the tilt of a misaligned frame and a constant world force look
    alike (both a sideways force the attitude does not explain): listed, not hidden."""
    result = analyses["mocap_misalignment"]
    assert result.cause == "mocap_misalignment" and "external_force" in result.confused


@pytest.mark.parametrize("name", ["motor_gains", "torque_bias"])
def test_a_single_effect_is_tried_replaced_by_pairs_and_kept(analyses, name):
    """The swap step (discrepancy/swap.py) tries the named effect replaced by pairs of the others
    that explained part of the flight (unequal motors by a thrust gain with a torque); none
    predicts significantly better, so none is taken. (On the delay and the misaligned frame
    fewer than two other effects explain anything: there is no pair to try.)"""
    result = analyses[name]
    assert [t.replaced for t in result.swaps] == [name]
    trial = result.swaps[0]
    assert len(trial.replacement) == 2 and not trial.passes and not trial.accepted
    assert result.causes[0].replaced == []
