"""The swap step takes back a cause that forward selection named because it imitates others.

The flight: the thesis vehicle with a thrust gain of 1.05 and a constant torque bias of
(0.1, −0.07, 0) N m, flown closed loop by the PID baseline designed for the nominal vehicle
along square_z compressed to 30 s, with motion-capture noise (0.5 mm, 0.2°) and 5 % lost
frames. Unequal motors give a thrust gain and a roll/pitch torque at once, so forward
selection names `motor_gains` first (it explains more alone than either true effect) and then
the `torque_bias` that the motors' thrust-proportional torque leaves; with the bias named the
four motor gains are equal, one thrust gain, and the swap step puts `thrust_gain` in their
place. That a single effect is not swapped is checked on every single-effect flight of
test_discrepancy_finds_new_effects.py and test_discrepancy_finds_hidden_effects.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from discrepancy.report import summary, write
from discrepancy.selection import HeldOut, SelectionConfig
from discrepancy.swap import better, look_alike

HIDDEN = {"thrust_gain": {"k": 1.05}, "torque_bias": {"tx_nm": 0.1, "ty_nm": -0.07, "tz_nm": 0.0}}


@pytest.fixture(scope="module")
def result(synthetic_log, analysed):
    return analysed([synthetic_log(HIDDEN, None, "square_z_30s")])


def test_the_motor_gains_that_imitate_a_thrust_gain_and_a_torque_bias_are_swapped_for_them(result):
    assert result.results[0].candidate.effect == "motor_gains"      # the greedy first pick
    assert sorted(result.cause_names) == ["thrust_gain", "torque_bias"], [
        (t.replaced, t.label, t.accepted, t.verdict) for t in result.swaps]
    named = {c.effect: c for c in result.causes}
    assert abs(named["thrust_gain"].params["k"] - 1.05) <= 0.03 * 1.05
    bias = named["torque_bias"].params
    assert bias["tx_nm"] == pytest.approx(0.1, rel=0.15) and bias["ty_nm"] == pytest.approx(-0.07, rel=0.15)
    assert abs(bias["tz_nm"]) <= 0.15 * 0.1
    assert not any(c.proxy for c in result.causes)
    taken = [t for t in result.swaps if t.accepted]
    assert [(t.replaced, t.replacement) for t in taken] == [("motor_gains", ("thrust_gain",))]
    assert named["thrust_gain"].replaced == ["motor_gains"] and named["torque_bias"].replaced == []
    # every cause of the final set adds significantly to those before it, and no swap of it does better
    assert all(c.gain_increment > 0.01 for c in result.causes)
    last = max(t.round for t in result.swaps)
    assert {t.replaced for t in result.swaps if t.round == last} == {"thrust_gain", "torque_bias"}
    assert not any(t.accepted for t in result.swaps if t.round == last)


def test_the_report_and_the_summary_say_what_was_swapped(result, tmp_path):
    written = json.loads(write(result, tmp_path)["report"].read_text())
    first = written["causes"][0]
    assert written["cause"] == first["effect"] and written["params"] == first["params"]
    assert {c["effect"]: c["replaced"] for c in written["causes"]}["thrust_gain"] == ["motor_gains"]
    taken = [s for s in written["swaps"] if s["accepted"]]
    assert len(taken) == 1 and taken[0]["replaced"] == "motor_gains" and taken[0]["by"] == ["thrust_gain"]
    assert taken[0]["passes"] and taken[0]["score"] < 0 and taken[0]["tried"][0]["by"] == ["thrust_gain"]
    text = summary(result)
    assert "Swap step: `motor_gains` was taken back, `thrust_gain` in its place" in text


def _held(sse) -> HeldOut:
    """Held-out errors of a model over windows of 50 poses each (noise units)."""
    sse = np.asarray(sse, dtype=float)
    samples = np.full(len(sse), 50.0)
    return HeldOut(sse, sse * 1e-6, sse * 1e-4, samples)


def test_a_swap_with_as_many_parameters_must_predict_significantly_better():
    config = SelectionConfig()
    rng = np.random.default_rng(0)
    named = _held(300.0 * (1 + 0.05 * rng.random(30)))

    def scaled(factor):
        return _held(named.sse * factor * (1 + 0.01 * rng.standard_normal(30)))

    assert better(named, scaled(0.97), 0, config)             # 1.5 % less error, consistently
    assert not better(named, scaled(0.999), 0, config)        # 0.05 % less error: under min_gain
    assert not better(named, scaled(0.97), 40, config)        # not worth 40 more parameters
    assert not better(named, scaled(1.03), 0, config)


def test_a_swap_with_fewer_parameters_needs_only_to_predict_as_well():
    config = SelectionConfig()
    rng = np.random.default_rng(1)
    named = _held(300.0 * (1 + 0.05 * rng.random(30)))
    same = _held(named.sse * (1 + 1e-4 * rng.standard_normal(30)))
    assert better(named, same, -3, config)                               # equal motor gains → one thrust gain
    assert not better(named, _held(named.sse * 1.1), -3, config)        # the dropped parameters mattered
    assert look_alike(named, same, -3, config)
    assert not look_alike(named, _held(named.sse * 1.3), 0, config)      # 14 % more error: told apart
