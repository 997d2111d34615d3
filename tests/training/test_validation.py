"""Checkpoint selection by validation flights (training.validation, quad train --validate)."""

import csv
import json

import numpy as np
import pytest
import torch

from sim.trajectories import TRAJECTORIES
from training import validation
from training.run import RunOptions, run_training
from training.td3 import load_checkpoint
from training.validation import (
    CRASH_PENALTY_M,
    POSITION_MOTOR_STD_RAD_S,
    UNSTEADY_PENALTY_M,
    HoverValidation,
    Validation,
    flight_score,
    hover_target_met,
    position_score,
    position_target_met,
    validate_hover,
    validate_position,
    validation_trajectories,
)


def test_validation_trajectories_are_fixed_inside_the_envelope_and_not_the_spec_ones():
    v = Validation()
    first, again = validation_trajectories(v), validation_trajectories(v)
    assert [t.waypoints for t in first] == [t.waypoints for t in again]
    assert len(first) == v.trajectories and all(len(t.waypoints) == v.waypoints for t in first)
    points = np.array([w for t in first for w in t.waypoints])
    assert np.abs(points[:, :2]).max() <= v.xy_m
    assert v.z_m[0] <= points[:, 2].min() and points[:, 2].max() <= v.z_m[1]
    spec = {w for t in TRAJECTORIES.values() for w in t.waypoints}
    assert not spec & {tuple(w) for w in points}
    other = validation_trajectories(Validation(seed=1))
    assert other[0].waypoints != first[0].waypoints


def test_a_flight_that_ends_early_scores_the_crash_penalty():
    assert flight_score({"max_steady_state_error_m": 0.03, "completed": True}) == 0.03
    assert flight_score({"max_steady_state_error_m": None, "completed": False}) == CRASH_PENALTY_M
    assert flight_score({"max_steady_state_error_m": 0.03, "completed": False}) == CRASH_PENALTY_M


def test_the_bundled_policy_s_validation_score_is_its_evaluation_level():
    """The bundled policy flies SPEC's trajectories within 0.2 cm: its validation flights
    (other waypoints, same envelope, its trim applied) land within 2 cm too, and all complete."""
    small = Validation(trajectories=2, waypoints=2)
    result = validate_position("policy/models/position.onnx", small)
    for sensing in ("ideal", "trained"):
        assert result[f"{sensing}_completed"] == 2
        assert 0.0 < result[f"{sensing}_score_m"] < 0.02
        assert result[f"{sensing}_motor_std_max_rad_s"] <= POSITION_MOTOR_STD_RAD_S   # no penalty added
    assert result["score"] == max(result["ideal_score_m"], result["trained_score_m"])
    assert result["target_met"]


def test_unsteady_motors_are_penalised_and_miss_the_target():
    """Seed 1 of the bundled command at 3.5·10⁵ steps: 0.7 cm, motor std 97 rad/s."""
    assert position_score(0.007, 2.7) == 0.007 and position_target_met(0.007, 2.7)
    assert position_score(0.007, 97.0) == pytest.approx(0.007 + UNSTEADY_PENALTY_M)
    assert not position_target_met(0.007, 97.0)
    assert position_score(0.05, 97.0) > position_score(0.30, 2.0)   # steady and off beats unsteady
    assert not position_target_met(0.021, 0.5)
    assert position_target_met(0.02, POSITION_MOTOR_STD_RAD_S)     # both limits inclusive
    assert position_score(1.0, None) == 1.0                        # nothing flew long enough to judge


def test_the_bundled_hover_policy_s_validation_score_is_its_rise_time():
    result = validate_hover("policy/models/hover.onnx", HoverValidation(episodes=20))
    assert result["success_rate"] == 1.0 and result["settled"] == 20
    assert result["score"] == pytest.approx(result["rise_time_s"]) and 0.3 < result["score"] < 1.2
    assert result["target_met"] == (result["rise_time_s"] <= 1.0)


def test_the_hover_target_needs_both_success_and_rise_time():
    assert hover_target_met({"success_rate": 0.99, "rise_time_s": 1.0})
    assert not hover_target_met({"success_rate": 0.98, "rise_time_s": 0.5})
    assert not hover_target_met({"success_rate": 1.0, "rise_time_s": 1.01})
    assert not hover_target_met({"success_rate": 1.0, "rise_time_s": None})     # none settled


def test_until_target_stops_at_the_first_validation_that_meets_it(tmp_path, monkeypatch):
    """The training is real; the validation is told to pass from the second checkpoint on."""
    calls = []

    def fake_validation(checkpoint):
        calls.append(checkpoint)
        return {"score": 1.0 / len(calls), "target_met": len(calls) >= 2}

    monkeypatch.setattr(validation, "validate_checkpoint", fake_validation)
    options = RunOptions(task="hover", preset="fast", steps=4000, learning_starts=500, checkpoint_every=1000,
                         progress=False, validate=True, until_target=True)
    run = run_training(options, tmp_path / "run")
    assert len(calls) == 2 and [p.name for p in run.checkpoints] == ["step_1008.pt", "step_2000.pt"]
    assert run.summary["stopped_early"] and run.summary["env_steps"] == 2000
    assert run.summary["validation"]["target_met_at_steps"] == 2000
    assert run.summary["validation"]["best"] == "step_2000.pt"
    command = json.loads((tmp_path / "run" / "config.json").read_text())["command"]
    assert command.endswith(f"--validate --until-target --out {tmp_path / 'run'}")


def test_until_target_needs_validation():
    with pytest.raises(ValueError, match="until_target needs validate"):
        RunOptions(task="hover", until_target=True)


def test_validate_keeps_the_best_checkpoint_and_does_not_change_the_training(tmp_path, monkeypatch):
    """Each checkpoint flies two validation trajectories of one waypoint, not the six of four
    (80 s each) of Validation(): which checkpoint is kept, and that validating leaves the
    training as it was, do not depend on how many flights score it."""
    few, validate_position_ = Validation(trajectories=2, waypoints=1), validation.validate_position
    monkeypatch.setattr(validation, "validate_position", lambda path: validate_position_(path, few))
    base = dict(task="position", preset="fast", steps=2000, learning_starts=500, checkpoint_every=1000,
                progress=False)
    plain = run_training(RunOptions(**base), tmp_path / "plain")
    chosen = run_training(RunOptions(**base, validate=True), tmp_path / "validated")
    for name in ("actor", "critic"):
        a = getattr(load_checkpoint(plain.final), name).state_dict()
        b = getattr(load_checkpoint(chosen.final), name).state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a), name
    with (tmp_path / "validated" / "validation.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["checkpoint"] for r in rows] == [p.name for p in chosen.checkpoints]      # 1008, 2000 steps
    assert int(rows[-1]["env_steps"]) == chosen.summary["env_steps"]
    scores = [float(r["score"]) for r in rows]
    best = rows[int(np.argmin(scores))]["checkpoint"]
    assert chosen.summary["validation"] == {"best": best, "score": pytest.approx(min(scores)),
                                            "target_met_at_steps": None}
    kept = tmp_path / "validated" / "checkpoints" / best
    assert (tmp_path / "validated" / "best.pt").read_bytes() == kept.read_bytes()
    assert chosen.best is not None and chosen.best.exists()
    command = json.loads((tmp_path / "validated" / "config.json").read_text())["command"]
    assert command.endswith(f"--validate --out {tmp_path / 'validated'}")
