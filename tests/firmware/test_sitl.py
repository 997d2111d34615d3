"""Software in the loop (sitl.simulator, sitl.launch): the simulated world alone, then whole
flights of the real flight-runtime process against the simulator process, in lockstep."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from sim.vehicle import bundled_vehicle, load_vehicle
from sitl.simulator import SCENARIOS, Fault, MocapQueue, SitlWorld, get_scenario

VEHICLE = load_vehicle(bundled_vehicle("thesis"))
ROOT = Path(__file__).resolve().parents[2]


def world(scenario="hover", **kw) -> SitlWorld:
    return SitlWorld(VEHICLE, get_scenario(scenario), physics_dt_s=0.002, noise=None, **kw)


def test_every_scenario_names_a_trajectory_and_known_faults():
    assert {"hover", "liftoff", "z", "square", "square_z", "dropout", "latency_spike", "weak_motor",
            "gust"} <= set(SCENARIOS)
    for name in SCENARIOS:
        world(name)                                  # builds: fault kinds are known
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        get_scenario("nope")
    assert get_scenario("square_z", 4.0).trajectory.duration_s == 20.0


def test_the_vehicle_rests_on_the_floor_disarmed_and_climbs_with_more_than_hover_speed():
    w = world()
    for _ in range(50):
        w.advance(0.02)
    assert w.state[0, 2] == pytest.approx(0.0, abs=1e-6)     # 0 rad/s is clipped to the minimum speed
    w.command[:] = VEHICLE.hover_command() * 1.05
    for _ in range(50):
        w.advance(0.02)
    assert w.state[0, 2] < -0.1 and w.completed


def test_a_vehicle_with_a_motor_delay_flies_lockstep_its_commands_acting_late():
    delayed_vehicle = dataclasses.replace(VEHICLE, effects=VEHICLE.effects.with_effect("motor_delay",
                                                                                       delay_s=0.05))
    prompt, delayed = world(control_period_s=0.02), SitlWorld(
        delayed_vehicle, get_scenario("hover"), physics_dt_s=0.002, noise=None, control_period_s=0.02)
    for w in (prompt, delayed):
        w.command[:] = VEHICLE.hover_command() * 1.3
    start = prompt.state[0, 2]                     # a little above the floor
    z = []
    for _ in range(6):
        for w in (prompt, delayed):
            w.advance(0.02)
        z.append((prompt.state[0, 2], delayed.state[0, 2]))
    assert z[1][0] < start - 1e-3                  # at 40 ms the prompt vehicle climbs ...
    assert z[1][1] > start + 1e-3                  # ... the delayed one still sinks at idle
    assert z[5][1] < z[3][1] - 1e-4                # and climbs once its command arrives
    with pytest.raises(ValueError, match="lockstep SITL only"):
        SitlWorld(delayed_vehicle, get_scenario("hover"), physics_dt_s=0.002, noise=None)


def test_faults_act_on_trajectory_time_which_starts_at_arming():
    w = world("weak_motor")
    assert w.tau() == -math.inf and w.target().tolist() == [0.0, 0.0, -1.0]
    w.flight_start_s = 1.0
    w.t = 6.5
    weak = w.model(True, False)
    assert weak.rotor_scale == (0.8, 1.0, 1.0, 1.0)
    assert w._active("weak_motor", w.tau()) is None             # tau 5.5 < 6
    w.t = 7.5
    assert w._active("weak_motor", w.tau()) is not None


def test_a_dropout_loses_every_frame_of_its_window_and_random_drops_are_seeded():
    w = world("dropout")
    w.flight_start_s = 0.0
    seen = []
    for k in range(400):
        w.t = k * 0.02
        seen.append(w.capture() is not None)
    seen = np.array(seen)
    lost = np.flatnonzero(~seen) * 0.02
    assert lost.min() == pytest.approx(6.0) and lost.max() == pytest.approx(6.98) and (~seen).sum() == 50
    a, b = world(drop_fraction=0.1, seed=3), world(drop_fraction=0.1, seed=3)
    drops_a = [a.capture() is None for _ in range(1000)]
    assert drops_a == [b.capture() is None for _ in range(1000)]
    assert 60 < sum(drops_a) < 140


def test_a_latency_spike_delays_delivery_in_order_without_rewinding_time_stamps():
    w = world("latency_spike")
    w.flight_start_s = 0.0
    queue, delivered = MocapQueue(), []
    for k in range(400):
        w.t = k * 0.02
        queue.measure(w, k * 20_000_000)
        for payload, frame in queue.due(w.t):
            stamp, number = struct.unpack_from("<QI", payload)
            delivered.append((w.t, frame, stamp))
    frames = [f for _, f, _ in delivered]
    assert frames == sorted(frames) == list(range(400))            # none lost, none reordered
    age = {f: t - stamp * 1e-9 for t, f, stamp in delivered}
    assert age[299] == pytest.approx(0.0) and age[340] == pytest.approx(0.1)   # before, during the spike
    gap = [t for t, f, _ in delivered if 6.0 <= t < 6.1]
    assert not gap                                                   # nothing arrives for 0.1 s


def test_extra_faults_are_added_to_the_scenario_and_unknown_kinds_refused():
    w = world(extra_faults=(Fault("gust", 1.0, 0.5, value=3.0),))
    assert w.model(False, True).vehicle.effects.external_force.fx_n == 3.0
    with pytest.raises(ValueError, match="unknown fault 'hail'"):
        world(extra_faults=(Fault("hail", 1.0),))
    with pytest.raises(ValueError, match="drop_fraction"):
        world(drop_fraction=1.0)
    assert dataclasses.replace(get_scenario("gust")).faults[0].value == 8.0


# --- whole flights: the flight-runtime process against the simulator process, lockstep ------------

def sitl(tmp_path, *argv):
    import argparse

    from sitl.launch import fly
    from tools.sitl_cmd import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return fly(parser.parse_args(["--lockstep", "--no-plots", "--out", str(tmp_path), *argv]))


def modes(report):
    return [(e["from"], e["mode"]) for e in report["events"] if e["from"] != e["mode"]]


def export_actor(path, sha, scale=0.05):
    import onnx
    import torch

    from training.export import actor_to_onnx, set_metadata
    from training.td3 import Actor

    torch.manual_seed(0)
    actor = Actor(15, -np.ones(4), np.ones(4), (16, 16))
    with torch.no_grad():
        for p in actor.parameters():
            p.mul_(scale)
    model = actor_to_onnx(actor)
    set_metadata(model, {"obs_layout": "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz",
                         "action_low_rad_s": "100", "action_high_rad_s": "750", "control_period_s": "0.02",
                         "task": "position", "reward": "type2", "vehicle_sha256": sha, "train_steps": "0",
                         "seed": "0", "producer_version": "test"})
    onnx.save(model, str(path))
    return path


def test_pid_takes_off_and_flies_a_short_square_on_the_estimate_within_a_decimetre(tmp_path):
    report = sitl(tmp_path, "--scenario", "square", "--policy", "pid", "--segment-s", "10")
    assert report["completed"] and modes(report) == [("DISARMED", "ARMED"), ("ARMED", "FLYING")]
    assert len(report["steady_state_error_m"]) == 5 and report["max_steady_state_error_m"] < 0.05
    assert report["estimator"]["vel_rmse_mps"] < 0.05 and report["estimator"]["rate_rmse_radps"] < 0.1
    assert report["tick"]["deadline_misses"] == 0 and report["answer_timeouts"] == 0
    tick = report["tick"]              # our code's CPU time beside the wall time, preempted ticks apart
    assert 0 < tick["compute_cpu_p50_ms"] <= tick["compute_cpu_p99_ms"]
    assert 0 <= tick["preempted_fraction"] <= 1
    assert json.loads((tmp_path / "report.json").read_text())["trajectory"] == "square"


def test_the_bundled_position_policy_flies_square_z_on_the_runtime_s_estimate_within_5_cm(tmp_path):
    """The SITL target: every square_z waypoint within 5 cm with the estimator in the loop
    (measured 1.3 cm; 0.5–0.8 cm over noise seeds 1–3, 2.0 cm with 10 % of the frames lost, README);
    the policy's set-point trim, from its metadata, is at work."""
    report = sitl(tmp_path, "--scenario", "square_z")                      # default: the bundled one
    assert report["controller"].endswith("position.onnx")
    assert report["completed"] and modes(report) == [("DISARMED", "ARMED"), ("ARMED", "FLYING")]
    assert report["max_steady_state_error_m"] <= 0.05
    assert report["target_trim_m"] is not None and max(map(abs, report["target_trim_m"])) > 0.01
    assert report["tick"]["deadline_misses"] == 0 and report["answer_timeouts"] == 0


def test_the_runtime_ticks_at_a_250_hz_policy_s_own_period_and_it_holds_level(tmp_path):
    report = sitl(tmp_path, "--scenario", "hover", "--policy",
                  str(ROOT / "policy" / "models" / "hover_250hz.onnx"), "--duration", "3")
    assert report["control_period_s"] == pytest.approx(0.004)
    assert report["max_tilt_rad"] < 0.1 and report["tick"]["ticks"] >= 3.0 / 0.004
    assert report["answer_timeouts"] == 0 and report["estimator"]["rate_rmse_radps"] < 0.1
    # it never leaves the floor in these 3 s (mean motor command below hover): not completed
    assert not report["completed"] and report["end_reason"] == "timed_out"


def test_lockstep_is_deterministic_two_flights_of_one_scenario_are_identical(tmp_path):
    """The same policy, scenario and seed twice: the same true trajectory to the last bit, and the
    runtime saw the same frames at the same ticks (a policy that wobbles amplifies any difference)."""
    from sim.flightlog import read_log

    runs = [sitl(tmp_path / name, "--scenario", "liftoff", "--segment-s", "2") for name in ("a", "b")]
    truths = [read_log(r["truth_log"]) for r in runs]
    flights = [read_log(r["flight_log"]) for r in runs]
    assert len(truths[0]) == len(truths[1]) > 100
    for name in ("t", "x", "y", "z", "qw", "qx", "m1", "m2", "m3", "m4"):
        np.testing.assert_array_equal(truths[0][name], truths[1][name], err_msg=name)
    for name in ("t", "frame", "est_x", "est_u"):
        np.testing.assert_array_equal(flights[0][name], flights[1][name], err_msg=name)
    assert flights[0]["t"][0] == 0.0 and flights[0]["frame"][0] == 0     # frame 0 at tick 0
    for report in runs:
        assert report["answer_timeouts"] == report["lockstep_waits_timed_out"] == 0
        assert report["lockstep_triggers_overwritten"] == 0


def test_an_exported_actor_flies_and_every_motor_command_is_its_output_for_the_logged_estimate(tmp_path):
    from policy.loader import load_policy
    from policy.observation import ObservationBuilder
    from sim.flightlog import read_log

    actor = export_actor(tmp_path / "actor.onnx", VEHICLE.sha256())
    report = sitl(tmp_path / "run", "--scenario", "hover", "--policy", str(actor), "--duration", "1")
    assert ("ARMED", "FLYING") in modes(report)
    log = read_log(report["flight_log"])
    policy = load_policy(actor)
    flying = np.flatnonzero(log["run_policy"] > 0.5)
    assert len(flying) > 20
    builder = ObservationBuilder.from_metadata(policy.metadata, 0.02)
    for k in flying:
        estimate = SimpleEstimate(log, k)
        obs = builder.update(estimate, log.stack(("target_x", "target_y", "target_z"))[k])
        np.testing.assert_allclose(log.motors[k], policy.rotor_speeds(policy.act(obs))[0], rtol=1e-5)


class SimpleEstimate:
    """A logged StateEstimate row read back (the columns the observation uses)."""

    def __init__(self, log, k):
        col = lambda *names: np.array([log[f"est_{n}"][k] for n in names])  # noqa: E731
        self.position, self.velocity_body = col("x", "y", "z"), col("u", "v", "w")
        self.euler, self.rates = col("phi", "theta", "psi"), col("p", "q", "r")


def test_a_policy_for_another_vehicle_is_refused_at_arming_naming_the_key(tmp_path):
    actor = export_actor(tmp_path / "actor.onnx", "ab" * 32)
    report = sitl(tmp_path / "run", "--scenario", "hover", "--policy", str(actor), "--duration", "0.5")
    assert "vehicle_sha256" in report["arm_refusal"]
    refusals = [e for e in report["events"] if e["from"] == e["mode"] == "DISARMED"]
    assert refusals and "arm refused" in refusals[0]["reason"] and "vehicle_sha256" in refusals[0]["reason"]
    assert modes(report) == []                                  # never armed


@pytest.mark.parametrize("scenario, duration, expected", [
    # the land failsafe flies level on its prediction; the pose back for failsafe.resume_after_s
    # resumes the flight
    ("dropout", 11.0, [("DISARMED", "ARMED"), ("ARMED", "FLYING"), ("FLYING", "FAILSAFE"),
                       ("FAILSAFE", "FLYING")]),
    ("dropout_short", 8.0, [("DISARMED", "ARMED"), ("ARMED", "FLYING")]),
    ("latency_spike", 8.5, [("DISARMED", "ARMED"), ("ARMED", "FLYING")]),
    ("weak_motor", 9.0, [("DISARMED", "ARMED"), ("ARMED", "FLYING")]),
    ("gust", 9.0, [("DISARMED", "ARMED"), ("ARMED", "FLYING")]),
])
def test_each_fault_gives_the_supervisor_transitions_it_should(tmp_path, scenario, duration, expected):
    report = sitl(tmp_path, "--scenario", scenario, "--policy", "pid", "--duration", str(duration))
    seen = modes(report)
    assert seen == expected, report["events"]
    events = {e["mode"]: e for e in report["events"]}
    if scenario == "dropout":
        armed = events["ARMED"]["t"]    # trajectory (and fault) time counts from `arm`, sent when
        # the runtime's status says it is ready: in lockstep that frame depends on status delivery
        # 0.5 s after the last pose; the runtime logs ARMED when it takes the command, which
        # may be a tick or two after the frame that sent it (so ±2 control periods)
        assert 6.46 <= events["FAILSAFE"]["t"] - armed <= 6.6
        resumed = [e for e in report["events"] if e["from"] == "FAILSAFE" and e["mode"] == "FLYING"][0]
        assert resumed["reason"] == "pose back for 0.5 s: flight resumed"
        assert 7.46 <= resumed["t"] - armed <= 7.6
        assert report["completed"] and report["terminated_at_s"] is None
    else:
        assert report["steady_state_error_m"][0] is None                          # (20 s segment)
        # completed only when the last second is held within 0.1 m of the target: the PID does not
        # for every fault (measured: gust 0.093 m; dropout_short 0.18, latency_spike 0.59 and
        # weak_motor 1.48 m off at the end), and the report then says so
        held = report["hold_error_m"] <= 0.1
        assert report["completed"] == held
        assert held or (report["end_reason"] == "timed_out" and "off its target" in report["reason"])


# --- the report tells the truth (SPEC §14 v2: completed, end_reason, reason; exit status) --------

def test_the_crazyflie_flies_liftoff_with_its_own_actuator_range_within_5_cm(tmp_path):
    """sim:// clamps to the vehicle's actuator (0-65535 duty here), not the thesis 100-750 rad/s."""
    import yaml

    report = sitl(tmp_path, "--scenario", "liftoff", "--policy", "pid", "--vehicle",
                  str(ROOT / "sim" / "vehicles" / "crazyflie21.yaml"))
    driver = yaml.safe_load((tmp_path / "runtime.yaml").read_text())["driver"]
    assert driver == "sim://drone1?min=0&max=65535"
    assert report["completed"] and report["end_reason"] == "completed" and report["reason"] is None
    assert report["max_steady_state_error_m"] <= 0.05


def end(**changes):
    from sitl.report import end_of_flight

    flight = {"armed": True, "refusal": None, "terminated": None, "within_limits": True,
              "max_tilt_rad": 0.1, "reached": True, "flown_s": 10.0, "length_s": 10.0,
              "errors": np.array([0.01, np.nan]), "hold_error_m": 0.02,
              "waypoints": ((0.0, 0.0, -1.0), (1.0, 0.0, -1.0))}
    return end_of_flight(**(flight | changes))


@pytest.mark.parametrize("changes, end_reason, words", [
    ({}, "completed", None),
    ({"armed": False, "refusal": "policy: metadata vehicle_sha256 …"}, "arm_refused", "vehicle_sha256"),
    ({"terminated": {"t": 7.5, "reason": "attitude beyond the limit"}}, "terminated", "t = 7.50 s: attitude"),
    ({"within_limits": False, "max_tilt_rad": 2.0}, "tumbled", "limit, 115° of tilt seen"),
    ({"within_limits": False, "limit_broken": "attitude"}, "tumbled", "attitude beyond SPEC §6's 90°"),
    ({"within_limits": False, "limit_broken": "box", "max_tilt_rad": 0.35}, "outside_limits",
     "SPEC §6's box"),
    ({"floor_impact_mps": 2.4}, "hit_floor", "met the floor at 2.40 m/s (more than 1 m/s)"),
    ({"floor_impact_mps": 0.6}, "completed", None),
    ({"reached": False, "flown_s": 4.0}, "timed_out", "after 4.00 s of its 10.00 s"),
    ({"errors": np.array([1.0, np.nan])}, "timed_out", "waypoint 1 (0.0, 0.0, -1.0) not reached: "
                                                       "steady-state error 1.000 m"),
    ({"hold_error_m": 0.98}, "timed_out", "mean error 0.980 m"),
    ({"hold_error_m": None}, "timed_out", "none flown"),
])
def test_every_flight_that_does_not_complete_says_why(changes, end_reason, words):
    got, reason = end(**changes)
    assert got == end_reason
    assert (reason is None) if words is None else (words in reason), reason


def test_a_flight_that_never_reaches_its_target_is_not_completed_and_quad_sitl_exits_1(tmp_path, capsys):
    """A flight held on the floor is not completed and `quad sitl` says so with its exit status; a
    weak random actor stands in for any controller that never gets there."""
    from tools.cli import main

    actor = export_actor(tmp_path / "actor.onnx", VEHICLE.sha256(), scale=0.01)
    code = main(["sitl", "--scenario", "hover", "--policy", str(actor), "--duration", "2", "--lockstep",
                 "--no-plots", "--out", str(tmp_path / "run")])
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert not report["completed"] and code == 1
    assert report["end_reason"] != "completed" and report["reason"] == report["end_detail"]
    assert report["reason"] and f"not completed ({report['end_reason']})" in capsys.readouterr().out


def test_quad_sitl_secure_flies_with_tls_access_control_and_signed_mavlink(tmp_path, capsys):
    """`quad sitl --secure`: keys made in DIR/keys, the simulator's motion capture and ground
    station as the mocap and ground TLS peers, the runtime as drone under Zenoh's access control
    (the clock and motors keys included), MAVLink signed both ways; the flight completes."""
    from tools.cli import main

    code = main(["sitl", "--scenario", "liftoff", "--segment-s", "4", "--lockstep", "--secure", "--no-plots",
                 "--no-view", "--out", str(tmp_path)])
    report = json.loads((tmp_path / "report.json").read_text())
    assert code == 0 and report["completed"], capsys.readouterr().out
    keys = tmp_path / "keys"
    assert all((keys / f"{name}.key").stat().st_mode & 0o777 == 0o600
               for name in ("drone", "ground", "mocap", "mavlink"))
    runtime_yaml = (tmp_path / "runtime.yaml").read_text()
    assert "tcp/" not in runtime_yaml and runtime_yaml.count("tls/127.0.0.1:") == 2
    runtime, ground = report["security"]["runtime_mavlink"], report["security"]["ground_mavlink"]
    assert runtime["heartbeats"] >= 1 and runtime["signature_rejected"] == 0     # the ground's, signed
    assert ground["received_signed"]["HEARTBEAT"] >= 1 and ground["rejected"] == 0
