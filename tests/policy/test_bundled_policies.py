"""The bundled policies meet the targets of issue 3 (a reduced episode count; bench/ has the full
protocol) and carry metadata the runtime accepts for the bundled thesis vehicle."""

from pathlib import Path

import pytest

from policy.loader import load_policy
from sim.vehicle import bundled_vehicle, load_vehicle
from training.evaluate import hover_report, open_setup, run_hover

MODELS = Path(__file__).resolve().parents[2] / "policy" / "models"
THESIS_SHA = load_vehicle(bundled_vehicle("thesis")).sha256()


def test_the_hover_policy_is_for_the_bundled_vehicle_at_50_hz():
    policy = load_policy(MODELS / "hover.onnx")
    meta = policy.metadata
    assert meta["task"] == "hover" and meta["vehicle_sha256"] == THESIS_SHA
    assert meta["control_period_s"] == pytest.approx(0.02)
    assert (meta["action_low_rad_s"], meta["action_high_rad_s"]) == (100.0, 750.0)


def test_the_hover_policy_recovers_from_80_degrees_every_time_within_a_second():
    report = hover_report(run_hover(open_setup("hover", MODELS / "hover.onnx"), episodes=40, seed=1000))
    assert report["success_rate"] == 1.0                      # target ≥ 0.99 (thesis 0.94)
    assert report["never_settled"] == 0
    assert report["rise_time_s"] <= 1.0                       # thesis 1.58 s
