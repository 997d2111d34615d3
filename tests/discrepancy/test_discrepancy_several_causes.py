"""Several effects hidden at once are all named, none extra, each fitted; what is left is reported.

Each flight: the thesis vehicle with two or three SPEC §5 effects, flown closed loop by the
PID baseline designed for the nominal vehicle along square_z compressed to 30 s, with
motion-capture noise (0.5 mm, 0.2°) and 5 % lost frames; the tool sees the log and the
nominal vehicle and searches the whole vocabulary by forward selection. Parameters within
15 % (a zero to 15 % of the effect's largest), gains within 3 % of their value. A second
magnitude of each combination is bench/discrepancy_sweep.py --combinations; a clean flight
is answered `none` with an empty `causes` in test_discrepancy_finds_hidden_effects.py.
"""

from __future__ import annotations

import json

import pytest
import yaml

from discrepancy.analysis import analyse
from discrepancy.learned import AXES
from discrepancy.report import report, summary, vehicle_text, write
from sim.vehicle import load_vehicle

CASES = {
    "drag+motor_lag": {"drag": {"d_xy": 1.0}, "motor_lag": {"tau_s": 0.06}},
    "motor_gains+drag+motor_delay": {"motor_gains": {"k": [1.04, 0.95, 1.0, 0.97]}, "drag": {"d_xy": 1.0},
                                     "motor_delay": {"delay_s": 0.03}},
}


@pytest.fixture(scope="module")
def analyses(synthetic_log, nominal):
    return {name: analyse([synthetic_log(effects, None, "square_z_30s")], nominal)
            for name, effects in CASES.items()}


def _close(found, true) -> bool:
    if isinstance(true, list):        # motor gains: within 3 % of each value
        return all(abs(f - t) <= 0.03 * t for f, t in zip(found, true))
    return abs(found - true) <= 0.15 * abs(true)


@pytest.mark.parametrize("name", list(CASES))
def test_every_hidden_effect_is_named_none_extra_and_fitted(analyses, name):
    hidden, result = CASES[name], analyses[name]
    named = {c.effect: c for c in result.causes}
    assert sorted(named) == sorted(hidden), [(c.effect, round(c.gain_increment, 4)) for c in result.causes]
    assert result.cause == result.causes[0].effect
    for effect, params in hidden.items():
        found = named[effect].params
        largest = max((abs(v) for v in params.values() if not isinstance(v, list)), default=0.0)
        for key, value in params.items():
            if value == 0.0:
                assert abs(found[key]) <= 0.15 * largest, (effect, key, found[key])
            else:
                assert _close(found[key], value), (effect, key, found[key], value)
        for key in set(found) - set(params):   # parameters not hidden stay near no effect
            neutral = named[effect].candidate.neutral(key)
            if neutral is not None and not isinstance(found[key], list):
                assert abs(found[key] - neutral) <= 0.15 * max(largest, 1e-9), (effect, key, found[key])
        assert not named[effect].proxy
    # each cause adds held-out gain, and the cumulative gain rises with every one
    gains = [c.gain for c in result.causes]
    assert all(c.gain_increment > 0.01 for c in result.causes) and gains == sorted(gains)
    assert result.gain == gains[-1] > 0.5


def test_the_report_lists_every_cause_and_what_is_left_per_axis(analyses, tmp_path):
    result = analyses["drag+motor_lag"]
    paths = write(result, tmp_path)
    written = json.loads(paths["report"].read_text())
    assert written == json.loads(json.dumps(report(result)))
    assert [c["effect"] for c in written["causes"]] == result.cause_names
    first = written["causes"][0]
    assert written["cause"] == first["effect"] and written["params"] == first["params"]
    assert written["gain"] == written["causes"][-1]["gain"]
    assert sum(c["gain_increment"] for c in written["causes"]) == pytest.approx(written["gain"], abs=1e-5)
    for c in written["causes"]:
        assert set(c) >= {"effect", "params", "gain", "gain_increment", "at_bound", "proxy",
                          "standard_errors"}
        assert all(v is not None and v > 0 for v in c["standard_errors"].values())
        assert c["at_bound"] == [] and c["proxy"] is False
    # what is left: 1 - gain overall, and per axis a share of the nominal error below 1 where a cause acts
    assert written["unexplained"] == pytest.approx(1 - written["gain"], abs=1e-5)
    share = written["unexplained_by_axis"]
    assert list(share) == list(AXES)
    assert share["x"] < 0.7 and share["roll"] < 0.7       # drag pushes along x, the lag shows in roll
    assert all(0 < v < 1.1 for v in share.values())
    learned = written["learned_residual"]
    assert learned["label"] == "not a physical cause" and set(learned["gain_by_axis"]) == set(AXES)
    assert learned["gain"] < 0.2        # both causes named: what is left is noise a ridge cannot predict
    # the extended vehicle carries every cause, loadable; the summary names each
    vehicle = load_vehicle(paths["vehicle"])
    assert vehicle.effects.drag.d_xy == pytest.approx(first["params"]["d_xy"] if first["effect"] == "drag"
                                                      else written["causes"][1]["params"]["d_xy"], rel=1e-5)
    assert vehicle.effects.motor_lag is not None
    assert yaml.safe_load(vehicle_text(result)) == result.extended.to_mapping()
    text = summary(result)
    assert "`drag`" in text and "`motor_lag`" in text and "## What is left" in text
    assert "not a physical cause" in text


def test_the_learned_residual_finds_an_effect_left_out(synthetic_log, nominal):
    """With only one of two hidden effects named, the ridge on what is left explains a real share of it."""
    from discrepancy.learned import learned_residual
    from discrepancy.residuals import kinematics
    from discrepancy.shooting import flight_blocks
    from discrepancy.tracks import make_tracks
    from sim.dynamics import Model

    log = synthetic_log(CASES["drag+motor_lag"], None, "square_z_30s")
    tracks = make_tracks([log], Model.from_vehicle(nominal))
    kins = [kinematics(t) for t in tracks]
    blocks = flight_blocks(tracks, kins, 4.0)
    lag_only = load_vehicle_with(nominal, "motor_lag", tau_s=0.06)
    both = load_vehicle_with(lag_only, "drag", d_xy=1.0)
    missing = learned_residual(lag_only, tracks, kins, blocks)
    complete = learned_residual(both, tracks, kins, blocks)
    assert missing.gain_by_axis["x"] > 0.3 and missing.gain_by_axis["x"] > complete.gain_by_axis["x"] + 0.25


def load_vehicle_with(vehicle, effect, **params):
    import dataclasses
    return dataclasses.replace(vehicle, effects=vehicle.effects.with_effect(effect, **params))
