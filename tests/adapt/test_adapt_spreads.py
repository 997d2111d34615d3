"""adapt.spreads: report.json's causes (SPEC §11 v2) → what training draws, and what it holds."""

from __future__ import annotations

import dataclasses

import pytest

from adapt.spreads import spreads_from_causes
from sim.vehicle import bundled_vehicle, load_vehicle

THESIS = load_vehicle(bundled_vehicle("thesis"))
CAUSES = [
    {"effect": "motor_gains", "params": {"k": [1.08, 0.98, 1.0, 0.94]},
     "standard_errors": {"k1": 1e-3, "k2": 2e-3, "k4": 1e-3}},         # k3 the gauge, not fitted
    {"effect": "motor_imbalance", "params": {"motor": 2, "k": 0.9}, "standard_errors": {"k": None}},
    {"effect": "drag", "params": {"d_xy": 0.3, "d_z": 0.1, "c_xy": 0.0, "c_z": 0.0},
     "standard_errors": {"d_xy": 0.002, "d_z": 0.001}},
]


def extended():
    effects = THESIS.effects
    for cause in CAUSES:
        effects = effects.with_effect(cause["effect"], **cause["params"])
    return dataclasses.replace(THESIS, effects=effects)


def test_each_fitted_parameter_is_drawn_within_k_sigma_and_the_rest_is_held():
    found = spreads_from_causes(CAUSES, extended(), k=2.0)
    assert [s.label for s in found.spreads] == ["motor_gains.k[0]", "motor_gains.k[1]", "motor_gains.k[3]",
                                                "drag.d_xy", "drag.d_z"]
    assert (found.spreads[0].low, found.spreads[0].high) == pytest.approx((1.078, 1.082))
    assert found.sigmas == (1e-3, 2e-3, 1e-3, 0.002, 0.001)
    held = {h.label: h.why for h in found.held}
    assert set(held) == {"motor_gains.k[2]", "motor_imbalance.k", "drag.c_xy", "drag.c_z"}
    assert "search bound" in held["motor_imbalance.k"] and "not fitted" in held["drag.c_xy"]
    assert found.to_dict(extended())["spreads"][3] == {
        "parameter": "drag.d_xy", "value": 0.3, "sigma": 0.002, "low": pytest.approx(0.296),
        "high": pytest.approx(0.304)}


def test_a_share_of_the_value_widens_what_the_fit_claims_to_know_too_well():
    found = spreads_from_causes(CAUSES, extended(), k=2.0, min_rel=0.1)
    drag = {s.label: (s.low, s.high) for s in found.spreads}
    assert drag["drag.d_xy"] == pytest.approx((0.27, 0.33))
    assert drag["drag.d_z"] == pytest.approx((0.09, 0.11))
    with pytest.raises(ValueError, match="--spread"):
        spreads_from_causes(CAUSES, extended(), k=-1.0)
