"""The tool names a hidden effect, fits it within 15 % and reports a positive held-out gain.

Each flight: the thesis vehicle with one SPEC §5 effect at a realistic magnitude, flown
closed loop by the PID baseline (designed for the nominal vehicle) along square_z
compressed to 30 s (6 s per waypoint; the ground effect along take-offs and landings),
with motion-capture noise (0.5 mm, 0.2°) and 5 % lost frames; the tool sees only the
log and the nominal vehicle; it names the effect and nothing beside it. The exhaustive
magnitude × plan sweep, and every effect at a second magnitude on a second plan, are
bench/discrepancy_sweep.py.
"""

from __future__ import annotations

import pytest

CASES = {
    "none": (None, {}, "square_z_30s"),
    "drag": ("drag", {"d_xy": 1.0}, "square_z_30s"),                     # 0.39 N s/m per kg
    "motor_lag": ("motor_lag", {"tau_s": 0.06}, "square_z_30s"),
    "ground_effect": ("ground_effect", {"rotor_radius_m": 0.15}, "hops"),
    "thrust_gain": ("thrust_gain", {"k": 1.05}, "square_z_30s"),
    "motor_imbalance": ("motor_imbalance", {"motor": 2, "k": 0.9}, "square_z_30s"),
    "com_offset": ("com_offset", {"dx_m": 0.0, "dy_m": 0.01}, "square_z_30s"),
    "inertia": ("inertia", {"ixx": 0.065, "iyy": 0.065}, "square_z_30s"),
    "external_force": ("external_force", {"fx_n": 0.0, "fy_n": -0.75, "fz_n": 0.0}, "square_z_30s"),
    "battery_sag": ("battery_sag", {"s_per_s": 1e-3}, "square_z_30s"),   # 3 % over the flight
    "none_dash": (None, {}, "dash"),
}
"""The second magnitude of every effect, on a second plan, is bench/discrepancy_sweep.py --second."""


@pytest.fixture(scope="module")
def analyses(synthetic_log, analysed):
    """Every case analysed once: name -> Analysis (motor_lag's is also quad discrepancy's in
    test_discrepancy_cli and test_discrepancy_holdout)."""
    return {name: analysed([synthetic_log(effect, params, plan)])
            for name, (effect, params, plan) in CASES.items()}


@pytest.mark.parametrize("name", [n for n in CASES if CASES[n][0] is not None])
def test_the_hidden_effect_is_named_fitted_within_15_percent_and_gains(analyses, name):
    effect, params, _ = CASES[name]
    result = analyses[name]
    assert result.cause == effect, [(r.candidate.label, round(r.verdict.gain, 4)) for r in result.results]
    assert result.cause_names == [effect], [(c.effect, round(c.gain_increment, 4)) for c in result.causes]
    found = result.winner.params
    for key, true in params.items():
        if key == "motor":
            assert found[key] == true
        elif true == 0.0:
            assert abs(found[key]) < 0.15 * max(abs(v) for k, v in params.items() if k != "motor")
        else:
            assert found[key] == pytest.approx(true, rel=0.15), (key, found)
    assert result.winner.verdict.gain > 0.0


@pytest.mark.parametrize("name", [n for n in CASES if CASES[n][0] is None])
def test_a_flight_with_nothing_hidden_is_answered_none(analyses, name):
    result = analyses[name]
    assert result.cause == "none"
    assert result.winner is None and result.extended == result.vehicle and result.causes == []
    assert all(r.verdict.gain < 0.01 for r in result.results)


def test_a_thrust_gain_is_reported_as_confused_with_a_vertical_push_not_as_a_coin_toss(analyses):
    result = analyses["thrust_gain"]
    assert "external_force" in result.confused


def test_held_out_errors_of_the_extended_model_are_below_the_nominal_ones(analyses):
    for name in CASES:
        result = analyses[name]
        if result.winner is not None:
            ext, nom = result.winner.held.rmse(), result.nominal.rmse()
            assert ext["pos_rmse_m"] < nom["pos_rmse_m"], name
