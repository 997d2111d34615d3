"""The bundled policies meet the training targets (a reduced episode count; bench/ has the full
protocol) and carry metadata the runtime accepts for the bundled thesis vehicle."""

from pathlib import Path

import pytest

from policy.loader import load_policy
from sim.vehicle import bundled_vehicle, load_vehicle
from training.evaluate import (
    hover_report,
    open_setup,
    position_report,
    run_hover,
    run_position_policy,
    select_trajectories,
)
from training.validation import POSITION_MOTOR_STD_RAD_S

MODELS = Path(__file__).resolve().parents[2] / "policy" / "models"
THESIS_SHA = load_vehicle(bundled_vehicle("thesis")).sha256()


def test_the_hover_policy_is_for_the_bundled_vehicle_at_50_hz():
    policy = load_policy(MODELS / "hover.onnx")
    meta = policy.metadata
    assert meta.task == "hover" and meta.vehicle_sha256 == THESIS_SHA
    assert meta.control_period_s == pytest.approx(0.02)
    assert (meta.action_low_rad_s, meta.action_high_rad_s) == (100.0, 750.0)


def test_the_hover_policy_recovers_from_80_degrees_every_time_within_a_second():
    report = hover_report(run_hover(open_setup("hover", MODELS / "hover.onnx"), episodes=40, seed=1000))
    assert report["success_rate"] == 1.0                      # target ≥ 0.99 (thesis 0.94)
    assert report["never_settled"] == 0
    assert report["rise_time_s"] <= 1.0                       # thesis 1.58 s


def test_the_250_hz_hover_policy_runs_at_4_ms_and_recovers_as_the_50_hz_one_does():
    """hover_250hz.onnx: quad train hover --control-period 0.004 --validate (README); 100
    evaluation episodes gave 99 % and 0.39 s; 40 others here (24 s = 6000 steps each)."""
    setup = open_setup("hover", MODELS / "hover_250hz.onnx")
    assert setup.policy.control_period_s == pytest.approx(0.004) and setup.vehicle_matches
    report = hover_report(run_hover(setup, episodes=40, seed=1000))
    assert report["episode_steps"] == 6000
    assert report["success_rate"] >= 0.95 and report["rise_time_s"] <= 1.0


def test_the_crazyflie_hover_policy_flies_its_own_vehicle_at_100_hz_and_recovers_within_a_second():
    """crazyflie_hover.onnx: quad train --config training/configs/crazyflie_hover.yaml (the
    nominal Crazyflie 2.1, PWM duty commands); SPEC §7's 100 episodes gave 100 % and 0.27 s."""
    setup = open_setup("hover", MODELS / "crazyflie_hover.onnx", bundled_vehicle("crazyflie21"))
    meta = setup.policy.metadata
    assert meta.vehicle_sha256 == load_vehicle(bundled_vehicle("crazyflie21")).sha256()
    assert (meta.action_low_rad_s, meta.action_high_rad_s) == (0.0, 65535.0)
    assert meta.control_period_s == pytest.approx(0.01) and setup.vehicle_matches
    report = hover_report(run_hover(setup, episodes=40, seed=1000))
    assert report["success_rate"] >= 0.99 and report["never_settled"] == 0
    assert report["rise_time_s"] <= 1.0


SPEC15_NAMES = "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz"


def test_the_position_policy_is_for_the_bundled_vehicle_sees_what_it_was_trained_on_and_is_trimmed():
    meta = load_policy(MODELS / "position.onnx").metadata
    assert meta.task == "position" and meta.reward == "type2"
    assert meta.vehicle_sha256 == THESIS_SHA and meta.control_period_s == pytest.approx(0.02)
    assert ",".join(meta.obs_layout) == SPEC15_NAMES                  # it takes SPEC §6's 15 values
    trained = meta.strings["trained_obs_layout"]
    assert trained == "u,v,w,phi,theta,psi,p,q,r,dx,dy,dz"                 # and picks these (relative)
    task = meta.task_config
    assert task["delta_limit_m"] == 0.5 and task["runtime_estimator"]
    assert meta.target_trim.to_dict() == {"gain_xy_per_s": 0.4, "gain_z_per_s": 2.0,
                                               "radius_m": 0.5, "limit_m": 0.3}


@pytest.mark.parametrize("sensing", ["ideal", "trained"])
def test_the_position_policy_flies_every_trajectory_within_2_cm_with_steady_motors(sensing):
    """The 2 cm target on every waypoint of SPEC §7's four trajectories. Measured when
    bundled (docs/results.md): ideal sensing 0.00–0.17 cm, on the runtime's estimator it was
    trained on 0.00–0.11 cm; the largest motor std over a waypoint's last second 2.7 rad/s
    (min–max chatter is 160–290)."""
    setup = open_setup("position", MODELS / "position.onnx")
    flights = run_position_policy(setup, select_trajectories("all"), sensing=sensing)
    report = position_report(flights, "position.onnx")
    assert report["all_completed"]
    assert report["max_steady_state_error_m"] <= 0.02
    stds = [s for t in report["trajectories"].values() for s in t["motor_std_rad_s"] if s is not None]
    assert max(stds) <= POSITION_MOTOR_STD_RAD_S
