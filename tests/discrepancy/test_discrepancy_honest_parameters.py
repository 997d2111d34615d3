"""A fitted parameter that ends at its search bound is flagged as a proxy, never passed off as a finding.

The flight: the thesis vehicle with its roll and pitch inertia at 6x the nominal, beyond the
inertia candidate's 5x bound, flown closed loop with motion-capture noise and lost frames.
The tool must name inertia (nothing else explains it), and say that Ixx and Iyy are
bound-limited: in report.json (`at_bound`, `proxy`, a `causes` entry), in summary.md in
words, in vehicle_extended.yaml as a comment on the values, and without standard errors
for them.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import yaml

from discrepancy.analysis import analyse, standard_errors
from discrepancy.candidates import Candidate, Param, bound_limited
from discrepancy.progress import Progress, bar
from discrepancy.report import report, summary, vehicle_text, write
from sim.vehicle import load_vehicle

IXX = 0.054098   # thesis nominal roll and pitch inertia [kg m²]


@pytest.fixture(scope="module")
def beyond(synthetic_log, nominal, tmp_path_factory):
    """(analysis, progress messages, output folder) of the 6x-inertia flight."""
    log = synthetic_log("inertia", {"ixx": 6 * IXX, "iyy": 6 * IXX}, "square_z_30s")
    messages = []
    analysis = analyse([log], nominal, progress=messages.append)
    out = tmp_path_factory.mktemp("beyond")
    write(analysis, out)
    return analysis, messages, out


def test_a_true_value_beyond_the_bound_is_named_but_flagged_at_the_bound(beyond):
    analysis, _, _ = beyond
    assert analysis.cause == "inertia"
    w = analysis.winner
    assert sorted(w.at_bound) == ["ixx", "iyy"] and w.proxy
    bound = analysis.winner.candidate.params[0].upper
    assert w.params["ixx"] == pytest.approx(bound, rel=1e-3) and bound < 6 * IXX


def test_the_report_lists_the_bound_limited_parameters_and_marks_the_cause_a_proxy(beyond):
    analysis, _, out = beyond
    written = json.loads((out / "report.json").read_text())
    assert written == json.loads(json.dumps(report(analysis)))
    assert written["at_bound"] == ["ixx", "iyy"] and written["proxy"] is True
    (cause,) = written["causes"]
    assert {k: cause[k] for k in ("effect", "params", "gain", "at_bound", "proxy")} == {
        "effect": "inertia", "params": written["params"], "gain": written["gain"],
        "at_bound": ["ixx", "iyy"], "proxy": True}
    assert cause["gain_increment"] == cause["gain"] and cause["standard_errors"]["ixx"] is None
    assert written["unexplained"] == pytest.approx(1 - written["gain"], abs=1e-5)
    # no standard error for a value the bound holds: its curvature measures nothing
    assert written["standard_errors"]["ixx"] is None and written["standard_errors"]["iyy"] is None


def test_the_summary_says_in_words_that_the_value_is_bound_limited_and_what_it_stands_for(beyond):
    analysis, _, _ = beyond
    text = summary(analysis)
    assert "bound-limited" in text and "proxy" in text and "outside the vocabulary" in text
    assert "weaker or later" in text   # what an inertia at its bound stands for
    assert "± " not in text.split("## How confident")[1].split("\n\n")[1]   # no ± for ixx, iyy


def test_the_extended_vehicle_carries_the_bound_limited_values_only_with_a_comment(beyond):
    analysis, _, out = beyond
    text = (out / "vehicle_extended.yaml").read_text()
    assert text == vehicle_text(analysis)
    flagged = [line for line in text.splitlines() if "BOUND-LIMITED" in line]
    assert [line.split(":")[0].strip() for line in flagged] == ["ixx", "iyy"]
    assert text.startswith("#") and "proxies" in text.splitlines()[1]
    assert yaml.safe_load(text) == analysis.extended.to_mapping()
    assert load_vehicle(out / "vehicle_extended.yaml").effects.inertia.ixx == pytest.approx(
        analysis.winner.params["ixx"])


def test_the_analysis_reports_its_progress_stage_by_stage(beyond):
    analysis, messages, _ = beyond
    bars = [m for m in messages if "/" in m and "[" in m]
    for c in analysis.results:
        assert any(c.candidate.label in m and "held-out score" in m for m in bars), c.candidate.label
    assert any(m.startswith("equation error [") for m in messages)
    assert any("iteration" in m for m in messages)   # inside the output-error fits too
    assert any("search bound" in m for m in messages)


# --- the parts, by hand ------------------------------------------------------------------------------

def test_only_a_bound_that_is_not_the_no_effect_value_counts():
    cand = Candidate("drag", (Param("d_xy", 0.0, 0.0, 5.0, 0.1), Param("d_z", 0.0, 0.0, 5.0, 0.1),
                              Param("c_xy", 0.0, 0.0, 5.0, 0.1)))
    # d_xy at the upper bound, d_z at 0 (no drag: its start, not a limit), c_xy inside
    assert bound_limited(cand, [5.0 - 1e-4, 0.0, 2.0]) == ["d_xy"]
    lag = Candidate("motor_lag", (Param("tau_s", 0.05, 0.01, 0.5, 0.01),))
    assert bound_limited(lag, [0.01]) == ["tau_s"] and bound_limited(lag, [0.02]) == []


def test_standard_errors_hold_the_bound_limited_parameters_fixed():
    cand = Candidate("com_offset", (Param("dx_m", 0.0, -1, 1, 0.5), Param("dy_m", 0.0, -1, 1, 2.0)))
    cov = np.array([[4.0, 1.5], [1.5, 1.0]])   # C = I⁻¹ per unit scale
    free = standard_errors(cand, cov, 0.25, [])
    assert free == pytest.approx({"dx_m": 0.5 * np.sqrt(4.0 * 0.25), "dy_m": 2.0 * np.sqrt(1.0 * 0.25)})
    # dy at its bound: dx's variance given dy is C_xx − C_xy² / C_yy
    held = standard_errors(cand, cov, 0.25, ["dy_m"])
    assert held["dy_m"] is None
    assert held["dx_m"] == pytest.approx(0.5 * np.sqrt((4.0 - 1.5 ** 2 / 1.0) * 0.25))


def test_progress_lines_carry_the_elapsed_time_and_a_bar():
    times = iter([10.0, 12.5])
    stream = io.StringIO()
    progress = Progress(stream, clock=lambda: next(times))
    progress(f"equation error {bar(3, 12)}: drag")
    assert stream.getvalue() == "[   2.5 s] equation error [###·········] 3/12: drag\n"
    assert bar(0, 4, 4) == "[····] 0/4" and bar(4, 4, 4) == "[####] 4/4"
