"""quad evaluate (training.evaluate, tools.evaluate_cmd): the SPEC §7 protocol and its report."""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from policy.observation import LAYOUTS, TargetTrim
from sim.trajectories import TRAJECTORIES, Trajectory, steady_state_errors
from sim.vehicle import bundled_vehicle, load_vehicle
from tools.cli import main
from training import evaluate
from training.export import export_policy
from training.td3 import TD3Config, make_state, save_checkpoint

THESIS = load_vehicle(bundled_vehicle("thesis"))


def exported(folder, task: str, layout: str = "spec15", zero: bool = False, sha: str | None = None):
    """An untrained 16-16 actor exported as a policy for `task`; `zero`: it always answers a = 0."""
    torch.manual_seed(0)
    spec = LAYOUTS[layout]
    config = TD3Config(actor_hidden=(16, 16), critic_hidden=(8, 8))
    state = make_state(config, spec.dim, -np.ones(4), np.ones(4))
    if zero:
        last = [m for m in state.actor.net if hasattr(m, "weight")][-1]
        with torch.no_grad():
            last.weight.zero_()
            last.bias.zero_()
    meta = {"obs_layout": spec.obs_layout(), "action_low_rad_s": 100.0, "action_high_rad_s": 750.0,
            "control_period_s": 0.02, "task": task, "reward": "hover" if task == "hover" else "type2",
            "vehicle_sha256": sha or THESIS.sha256()}
    name = f"{task}_{layout}_{zero}_{meta['vehicle_sha256'][:8]}"
    ckpt = save_checkpoint(folder / f"{name}.pt", state, metadata=meta)
    return export_policy(ckpt, folder / f"{name}.onnx", {})


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    folder = tmp_path_factory.mktemp("policies")
    return {"hover": exported(folder, "hover"), "hover_zero": exported(folder, "hover", zero=True),
            "position": exported(folder, "position", "spec15+int_err+prev_action"),
            "other_vehicle": exported(folder, "hover", zero=True, sha="ab" * 32)}


def quad(*argv) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main([str(a) for a in argv])
    return code, out.getvalue()


# --- the protocol on hand-made cases ------------------------------------------------------------

def test_rise_time_is_when_roll_and_pitch_stay_below_the_threshold_to_the_end():
    t = np.arange(11) * 0.1
    euler = np.zeros((4, 11, 3))
    euler[0, :, 0] = [0.5, 0.3, 0.1, 0.04, 0.2, 0.01, 0, 0, 0, 0, 0]     # below, out again, settles at 5
    euler[1, :, 1] = [0.5, 0.04, 0.03, 0, 0, 0, 0, 0, 0, 0, 0.06]        # out again at the end: never
    euler[2, :, 2] = 1.0                                                # yaw does not count: settled at 0
    euler[3, :, 0] = -np.linspace(1, 0, 11) ** 2                        # below 0.05 from index 8 (0.04)
    rise = evaluate.rise_times(t, euler)
    assert rise[0] == pytest.approx(0.5)
    assert np.isnan(rise[1])
    assert rise[2] == 0.0
    assert rise[3] == pytest.approx(0.8)
    assert evaluate.rise_times(t, euler[0]) == pytest.approx(0.5)


def test_success_is_no_termination_and_the_rise_time_mean_is_over_settled_successes():
    t = np.arange(5) * 0.5
    euler = np.zeros((3, 5, 3))
    euler[0, :2, 0] = 0.3                   # settles at 1.0
    euler[1, :, 0] = 0.3                    # succeeds, never settles
    euler[2, 2:] = np.nan                   # terminated at step 2
    euler[2, :2, 0] = 0.3
    run = evaluate.HoverRun(t, euler, np.array([-1, -1, 2]), np.arange(3), 0.0)
    report = evaluate.hover_report(run)
    assert report["success_rate"] == pytest.approx(2 / 3)
    assert (report["successes"], report["settled"], report["never_settled"]) == (2, 1, 1)
    assert report["rise_time_s"] == pytest.approx(1.0)
    assert [e["success"] for e in report["per_episode"]] == [True, True, False]
    assert report["per_episode"][2]["terminated_step"] == 2


def test_the_waypoint_window_is_the_last_second_of_each_segment_as_for_the_steady_state_error():
    trajectory = TRAJECTORIES["square"]
    t = np.arange(int(trajectory.duration_s / 0.02)) * 0.02
    windows = evaluate.waypoint_windows(t, trajectory)
    assert [int(w.sum()) for w in windows] == [50] * 5
    assert t[windows[0]][0] == pytest.approx(19.0) and t[windows[0]][-1] == pytest.approx(19.98)
    rng = np.random.default_rng(0)
    position = rng.normal(0, 1, (len(t), 3))
    ours = [np.linalg.norm(position[w] - np.asarray(wp), axis=1).mean()
            for w, wp in zip(windows, trajectory.waypoints)]
    assert np.allclose(ours, steady_state_errors(t, position, trajectory))
    short = evaluate.waypoint_windows(t[:1500], trajectory)      # ended at 30 s: only waypoint 1
    assert short[0] is not None and all(w is None for w in short[1:])


def test_motor_std_is_taken_per_motor_over_each_waypoint_window_only():
    trajectory = TRAJECTORIES["liftoff"]
    t = np.arange(1000) * 0.02
    command = np.full((1000, 4), 400.0)
    command[:950, 0] = np.where(np.arange(950) % 2, 100.0, 750.0)     # chatter before the window: ignored
    command[950:, 1] = np.where(np.arange(50) % 2, 390.0, 410.0)      # ±10 inside it
    std = evaluate.motor_std(t, command, trajectory)
    assert std.shape == (1, 4)
    assert std[0] == pytest.approx([0.0, 10.0, 0.0, 0.0])


# --- the PID reference --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pid_report(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pid")
    code, out = quad("evaluate", "position", "--controller", "pid", "--json", folder / "pid.json")
    return code, out, json.loads((folder / "pid.json").read_text())


def test_the_pid_reference_holds_every_trajectory_within_1_cm(pid_report):
    code, out, report = pid_report
    assert code == 0
    assert set(report["trajectories"]) == set(TRAJECTORIES)
    for name, r in report["trajectories"].items():
        assert r["completed"], name
        assert r["max_steady_state_error_m"] < 0.01, name
        assert len(r["motor_std_rad_s"]) == len(TRAJECTORIES[name].waypoints)
    assert "square_z" in out and "max ss error" in out


def test_the_position_report_has_the_shape_of_spec_14(pid_report):
    _, _, report = pid_report
    assert report["task"] == "position" and report["controller"] == "pid"
    entry = report["trajectories"]["square_z"]
    assert {"steady_state_error_m", "max_steady_state_error_m", "motor_std_rad_s", "completed"} <= set(entry)
    assert len(entry["steady_state_error_m"]) == 5
    assert entry["max_steady_state_error_m"] == pytest.approx(max(entry["steady_state_error_m"]))


# --- policies end to end ------------------------------------------------------------------------

def test_a_policy_runs_the_hover_protocol_end_to_end_and_writes_json_and_plots(policies, tmp_path):
    code, out = quad("evaluate", "hover", "--policy", policies["hover_zero"], "--episodes", 20,
                     "--json", tmp_path / "h.json", "--plots", tmp_path / "plots")
    assert code == 0 and "success" in out
    report = json.loads((tmp_path / "h.json").read_text())
    assert report["task"] == "hover" and report["episodes"] == 20
    # a = 0 gives equal rotors, so no torque: the vehicle stays at its ±80° start, never settles
    assert report["success_rate"] == 1.0 and report["never_settled"] == 20 and report["rise_time_s"] is None
    assert report["vehicle_matches_policy"] is True and report["warnings"] == []
    assert (tmp_path / "plots" / "hover_attitude.png").stat().st_size > 0


def test_an_untrained_policy_fails_hover_and_the_report_says_so(policies, tmp_path):
    setup = evaluate.open_setup("hover", policies["hover"])
    report = evaluate.hover_report(evaluate.run_hover(setup, episodes=10, steps=300))
    assert 0.0 <= report["success_rate"] < 1.0
    assert report["successes"] + sum(not e["success"] for e in report["per_episode"]) == 10


def test_a_policy_runs_the_position_protocol_end_to_end_with_plots_and_logs(policies, tmp_path):
    code, out = quad("evaluate", "position", "--policy", policies["position"], "--trajectory", "liftoff",
                     "--json", tmp_path / "p.json", "--plots", tmp_path / "plots",
                     "--logs", tmp_path / "logs")
    assert code == 0 and "liftoff" in out
    report = json.loads((tmp_path / "p.json").read_text())
    assert list(report["trajectories"]) == ["liftoff"] and report["controller"] == "policy"
    entry = report["trajectories"]["liftoff"]
    assert len(entry["steady_state_error_m"]) == 1 and len(entry["motor_std_rad_s"]) == 1
    assert (tmp_path / "plots" / "position_liftoff.png").stat().st_size > 0
    assert (tmp_path / "logs" / "liftoff.csv").stat().st_size > 0


class Recorder:
    """A stand-in policy: records what it is shown and answers a fixed action (after `climb`
    ticks of full throttle)."""

    def __init__(self, layout: str, action, climb: int = 0):
        self.obs_layout = LAYOUTS[layout].names
        self.control_period_s, self.path = 0.02, "recorder"
        self.metadata = SimpleNamespace(in_graph=())     # it builds no part of its observation
        self.action, self.climb, self.seen = np.asarray(action, np.float32), climb, []

    def initial_state(self, n):
        return None                  # no state: the evaluation builds the whole layout

    def step(self, obs, state):
        self.seen.append(np.array(obs))
        action = self.action if len(self.seen) > self.climb else np.ones(4, np.float32)
        return np.tile(action, (len(obs), 1)), state


def recorder_setup(policy) -> evaluate.Setup:
    return evaluate.Setup(policy, THESIS, str(bundled_vehicle("thesis")), (), {}, True)


def test_the_policy_observes_delta_target_minus_position_the_error_integral_and_its_last_action():
    layout = "spec15+int_err+prev_action"
    spec, policy = LAYOUTS[layout], Recorder(layout, [-1.0, -1.0, -1.0, -1.0])   # idle: stays on the floor
    evaluate.run_position_policy(recorder_setup(policy), [TRAJECTORIES["z"]])
    seen = np.concatenate(policy.seen)
    assert len(seen) == 6000
    assert seen[0, spec.slice("position")] == pytest.approx([0.0, 0.0, -0.02], abs=1e-7)
    assert seen[0, spec.slice("delta")] == pytest.approx([0.0, 0.0, 0.02], abs=1e-7)      # waypoint (0,0,0)
    assert seen[1000, spec.slice("delta")] == pytest.approx([0.0, 0.0, -0.5], abs=1e-6)  # next waypoint
    assert seen[0, spec.slice("int_err")] == pytest.approx([0, 0, 0])
    assert seen[0, spec.slice("prev_action")] == pytest.approx([0, 0, 0, 0])
    assert seen[1, spec.slice("prev_action")] == pytest.approx([-1, -1, -1, -1])
    assert seen[1000, spec.slice("int_err")][2] == pytest.approx(0.0, abs=1e-3)    # on the floor: Δz ≈ 0


def test_a_trimmed_policy_is_shown_the_target_moved_by_the_integral_of_the_error_it_leaves():
    """The same idle flight with and without a trim: the trimmed Δ is the plain one plus the
    offset, which integrates the plain Δ at the per-axis gains up to its limit."""
    layout = "relative"
    delta = LAYOUTS[layout].slice("delta")
    plain, trimmed = Recorder(layout, [-1.0] * 4, climb=30), Recorder(layout, [-1.0] * 4, climb=30)
    trim = TargetTrim(gain_xy_per_s=0.0, gain_z_per_s=2.0, limit_m=0.3)
    evaluate.run_position_policy(recorder_setup(plain), [TRAJECTORIES["liftoff"]])
    trimmed_setup = replace(recorder_setup(trimmed), target_trim=trim)
    evaluate.run_position_policy(trimmed_setup, [TRAJECTORIES["liftoff"]])
    d_plain = np.concatenate(plain.seen)[:, delta].astype(float)
    d_trim = np.concatenate(trimmed.seen)[:, delta].astype(float)
    offset, expected = np.zeros(3), [np.zeros(3)]
    for k in range(1, len(d_plain)):
        offset = np.clip(offset + trim.gains * d_plain[k] * 0.02, -trim.limit_m, trim.limit_m)
        expected.append(offset.copy())
    np.testing.assert_allclose(d_trim - d_plain, expected, atol=2e-6)
    assert expected[-1][2] == pytest.approx(-0.3) and not np.any(np.array(expected)[:, :2])


def test_quad_evaluate_trim_overrides_the_policy_s_and_records_it(policies, tmp_path):
    code, _ = quad("evaluate", "position", "--policy", policies["position"], "--trajectory", "liftoff",
                   "--trim", 0.1, 1.0, "--trim-radius", 0.5, "--json", tmp_path / "t.json")
    assert code == 0
    assert json.loads((tmp_path / "t.json").read_text())["target_trim"] == {
        "gain_xy_per_s": 0.1, "gain_z_per_s": 1.0, "radius_m": 0.5, "limit_m": 0.3}
    code, _ = quad("evaluate", "position", "--policy", policies["position"], "--trajectory", "liftoff",
                   "--json", tmp_path / "u.json")
    assert code == 0 and "target_trim" not in json.loads((tmp_path / "u.json").read_text())
    assert quad("evaluate", "position", "--policy", policies["position"], "--trim-limit", 0.1,
                "--json", tmp_path / "v.json")[0] == 2


def test_the_attitude_limit_ends_a_flight_early_as_a_failure_but_the_floor_does_not():
    roll = Recorder("spec15", [1.0, -1.0, -1.0, 1.0], climb=25)   # up, then left motors off: rolls over
    idle = Recorder("spec15", [-1.0, -1.0, -1.0, -1.0])   # sits on the floor
    flips = evaluate.run_position_policy(recorder_setup(roll), [TRAJECTORIES["liftoff"]])[0]
    sits = evaluate.run_position_policy(recorder_setup(idle), [TRAJECTORIES["liftoff"]])[0]
    assert not flips.completed and len(flips.t) < 1000
    entry = evaluate.trajectory_report(flips)
    assert entry["completed"] is False and entry["max_steady_state_error_m"] is None
    assert entry["steady_state_error_m"] == [None]
    assert sits.completed and len(sits.t) == 1000
    assert evaluate.trajectory_report(sits)["max_steady_state_error_m"] == pytest.approx(1.0)  # on z = 0


def test_a_limit_broken_by_a_flight_s_last_step_fails_it_too():
    """The state after the last tick's step is checked as every earlier one is."""
    def flight(ticks):
        policy = Recorder("spec15", [1.0, -1.0, -1.0, 1.0], climb=25)
        trajectory = Trajectory("short", ((0.0, 0.0, -1.0),), ticks * 0.02)
        return evaluate.run_position_policy(recorder_setup(policy), [trajectory])[0]

    breach = len(flight(1000).t) - 1            # the first tick whose state is out of bounds
    assert 25 < breach < 1000
    assert flight(breach - 1).completed         # its last step still leads to a state within limits
    assert not flight(breach).completed         # its last step breaks the attitude limit


def test_evaluation_is_deterministic_for_a_seed(policies):
    setup = evaluate.open_setup("hover", policies["hover"])
    a = evaluate.run_hover(setup, episodes=8, seed=3, steps=200)
    b = evaluate.run_hover(setup, episodes=8, seed=3, steps=200)
    c = evaluate.run_hover(setup, episodes=8, seed=4, steps=200)
    assert np.array_equal(a.euler, b.euler, equal_nan=True)
    assert np.array_equal(a.terminated_step, b.terminated_step)
    assert not np.array_equal(a.euler[:, 0], c.euler[:, 0])
    assert np.array_equal(a.euler[1:, 0], c.euler[:-1, 0])      # episode i is seeded seed + i


def test_a_policy_for_the_other_task_is_refused_with_exit_2(policies, tmp_path, capsys):
    code = main(["evaluate", "position", "--policy", str(policies["hover"]),
                 "--json", str(tmp_path / "x.json")])
    assert code == 2
    assert "trained for the 'hover' task, not 'position'" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
    assert main(["evaluate", "hover", "--controller", "pid", "--json", str(tmp_path / "x.json")]) == 2
    assert main(["evaluate", "hover", "--json", str(tmp_path / "x.json")]) == 2


def test_another_vehicle_is_evaluated_with_a_warning_recorded_in_the_report(policies, tmp_path):
    code, out = quad("evaluate", "hover", "--policy", policies["other_vehicle"], "--episodes", 2,
                     "--json", tmp_path / "h.json")
    report = json.loads((tmp_path / "h.json").read_text())
    assert code == 0 and "warning: the policy was trained on another vehicle" in out
    assert report["vehicle_matches_policy"] is False and "another vehicle" in report["warnings"][0]


def test_trained_sensing_takes_the_measurement_chain_from_the_policys_task_config():
    trained = {"noise": {"position_sigma_m": 0.001, "attitude_sigma_rad": 0.0, "latency_ticks": 1},
               "estimated_velocities": True, "integral_limit_m_s": 1.5, "mass_rel": 0.1}
    setup = evaluate.Setup(Recorder("spec15+int_err", [0, 0, 0, 0]), THESIS, str(bundled_vehicle("thesis")),
                           (), trained, True)
    ideal = evaluate.task_config(setup, "position")
    as_trained = evaluate.task_config(setup, "position", "trained")
    assert ideal.layout == "spec15+int_err" and ideal.integral_limit_m_s == 1.5
    assert not ideal.noise.noisy and not ideal.estimated_velocities
    assert as_trained.noise.latency_ticks == 1 and as_trained.estimated_velocities
    assert not as_trained.randomisation.enabled
