"""`quad simulate --policy`: a position policy flies `sim.flight` through policy.pilot.PolicyPilot."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policy.loader import load_policy
from policy.pilot import PolicyPilot
from sim.flightlog import read_log
from sim.vehicle import bundled_vehicle
from tools.cli import main

MODELS = bundled_vehicle("thesis").parents[2] / "policy" / "models"
THESIS = str(bundled_vehicle("thesis"))


def test_the_bundled_position_policy_flies_square_z_within_a_centimetre(tmp_path, capsys):
    out = tmp_path / "flight.csv"
    code = main(["simulate", "--vehicle", THESIS, "--trajectory", "square_z", "--policy",
                 str(MODELS / "position.onnx"), "--out", str(out), "--no-view"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    worst = float(printed.split("max steady-state error ")[1].split()[0])
    assert worst < 0.01, printed                                 # 0.05 cm measured
    sidecar = json.loads(out.with_suffix(".json").read_text())
    assert sidecar["controller"] == "policy" and sidecar["policy"].endswith("position.onnx")
    assert sidecar["control_period_s"] == 0.02 and sidecar["policy_metadata"]["task"] == "position"
    log = read_log(out)
    assert len(log) == 5000 and np.all((log.motors >= 100) & (log.motors <= 750))


def test_the_pilot_carries_the_graph_state_and_starts_afresh_on_reset():
    pilot = PolicyPilot(load_policy(MODELS / "position.onnx"))
    state = np.zeros((1, 13))
    state[0, 2], state[0, 6] = -1.0, 1.0                           # 1 m up, level, at rest
    target = np.array([[0.0, 0.0, -1.05]])                          # 5 cm above: the trim integrates
    first = [pilot.update(state, target) for _ in range(50)]
    moved = pilot.state.copy()
    pilot.reset()
    again = [pilot.update(state, target) for _ in range(50)]
    assert np.array_equal(np.concatenate(first), np.concatenate(again))
    assert np.any(moved != pilot.policy.initial_state(1))            # the trim has moved
    assert first[0].shape == (1, 4) and np.all(np.isfinite(first[-1]))


@pytest.mark.parametrize(("options", "named"), [
    (("--policy", str(MODELS / "hover.onnx")), "a 'hover' policy"),
    (("--policy", str(MODELS / "position.onnx"), "--period", "0.01"), "runs every 0.02 s"),
    (("--policy", "no-such.onnx"), "no-such.onnx"),
])
def test_a_policy_that_cannot_fly_the_trajectory_is_refused_before_the_flight(tmp_path, capsys, options,
                                                                               named):
    out = tmp_path / "flight.csv"
    code = main(["simulate", "--vehicle", THESIS, "--trajectory", "liftoff", "--out", str(out), *options])
    assert code == 2 and named in capsys.readouterr().err and not out.exists()


def test_a_policy_trained_on_another_vehicle_flies_with_a_warning(tmp_path, capsys):
    out = tmp_path / "flight.csv"
    code = main(["simulate", "--vehicle", str(bundled_vehicle("crazyflie21")), "--trajectory", "liftoff",
                 "--policy", str(MODELS / "position.onnx"), "--out", str(out), "--no-view"])
    assert code in (0, 1) and "warning: policy: metadata vehicle_sha256" in capsys.readouterr().out
    assert out.exists()
