"""The safety supervisor (firmware_py.supervisor): every transition from a table, failsafes, arming
checks and the policy-metadata match."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from estimation.estimator import StateEstimate
from firmware_py.config import default_config
from firmware_py.supervisor import Condition, Decision, Mode, Supervisor
from sim import rotations
from sim.vehicle import bundled_vehicle, load_vehicle
from wire.messages import Command

PERIOD = 0.02
ARM, DISARM, TERMINATE = Command.ARM, Command.DISARM, Command.TERMINATE
LAYOUT = "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz"


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(bundled_vehicle("thesis"))


def estimate(t: float = 0.0, position=(0.0, 0.0, -0.02), euler=(0.0, 0.0, 0.0), age: float = 0.0,
             valid: bool = True, velocity=(0.0, 0.0, 0.0)) -> StateEstimate:
    zero = np.zeros(3)
    return StateEstimate(t, np.array(position, float), rotations.from_euler(*euler), np.array(euler, float),
                         np.array(velocity, float), zero, zero, age, valid)


GOOD = {}
STALE = {"age": 0.1}                                 # beyond the pose timeout (0.04), within the failsafe one
LOST = {"age": 0.6}                                  # beyond failsafe_timeout_s
INVALID = {"age": math.inf, "valid": False}
OUTSIDE = {"position": (3.5, 0.0, -1.0)}
TILTED_ARM = {"euler": (0.3, 0.0, 0.0)}              # above arm_level_limit_rad 0.2
TILTED_FLY = {"euler": (0.0, -1.3, 0.0)}             # above attitude_limit_rad 1.2
AIRBORNE = {"position": (0.0, 0.0, -1.0)}            # 0.98 m above where it was armed
SINKING = {"velocity": (0.0, 0.0, 0.5)}              # on the ground's altitude, but still moving down


def supervisor_in(mode: Mode, vehicle, **config) -> tuple[Supervisor, float]:
    """A supervisor brought to `mode` the way a flight gets there; returns it and the time."""
    sup = Supervisor(default_config(**config), vehicle, PERIOD)
    t = 0.0
    if mode is Mode.TERMINATED:
        sup.update(t, estimate(t), [TERMINATE])
    elif mode is not Mode.DISARMED:
        sup.update(t, estimate(t), [ARM])
        if mode is not Mode.ARMED:
            t += PERIOD
            sup.update(t, estimate(t))
        if mode is Mode.FAILSAFE:
            t += PERIOD
            sup.update(t, estimate(t, **OUTSIDE))
    assert sup.mode is mode
    return sup, t + PERIOD


TABLE = [
    # start mode, estimate, commands, expected mode, reason of the (last) transition or None
    (Mode.DISARMED, GOOD, [ARM], Mode.ARMED, "arm command: checks passed"),
    (Mode.DISARMED, STALE, [ARM], Mode.DISARMED, "arm refused: no fresh pose"),
    (Mode.DISARMED, INVALID, [ARM], Mode.DISARMED, "arm refused: no fresh pose"),
    (Mode.DISARMED, TILTED_ARM, [ARM], Mode.DISARMED, "arm refused: not level"),
    (Mode.DISARMED, OUTSIDE, [ARM], Mode.DISARMED, "arm refused: outside the geofence (x"),
    (Mode.DISARMED, SINKING, [ARM], Mode.DISARMED, "arm refused: not at rest: moving at 0.50 m/s"),
    (Mode.DISARMED, GOOD, [TERMINATE], Mode.TERMINATED, "terminate command"),
    (Mode.DISARMED, GOOD, [DISARM], Mode.DISARMED, None),
    (Mode.DISARMED, GOOD, [], Mode.DISARMED, None),
    (Mode.ARMED, GOOD, [], Mode.FLYING, "spin-up done"),
    (Mode.ARMED, STALE, [], Mode.FLYING, "spin-up done"),                # a lost frame is no loss
    (Mode.ARMED, LOST, [], Mode.DISARMED, "pose lost while armed"),
    (Mode.ARMED, INVALID, [], Mode.DISARMED, "pose lost while armed"),
    (Mode.ARMED, OUTSIDE, [], Mode.DISARMED, "outside the geofence"),
    (Mode.ARMED, GOOD, [DISARM], Mode.DISARMED, "disarm command"),
    (Mode.ARMED, GOOD, [TERMINATE], Mode.TERMINATED, "terminate command"),
    (Mode.ARMED, TILTED_FLY, [], Mode.TERMINATED, "attitude beyond the limit"),
    (Mode.FLYING, GOOD, [], Mode.FLYING, None),
    (Mode.FLYING, STALE, [], Mode.FLYING, None),
    (Mode.FLYING, LOST, [], Mode.FAILSAFE, "pose lost for 0.600 s"),
    (Mode.FLYING, INVALID, [], Mode.FAILSAFE, "pose lost"),
    (Mode.FLYING, OUTSIDE, [], Mode.FAILSAFE, "outside the geofence (x"),
    (Mode.FLYING, {"position": (0.0, 0.0, -3.5)}, [], Mode.FAILSAFE, "outside the geofence (altitude"),
    (Mode.FLYING, TILTED_FLY, [], Mode.TERMINATED, "attitude beyond the limit"),
    (Mode.FLYING, {**TILTED_FLY, **STALE}, [], Mode.FLYING, None),      # not judged on a prediction
    (Mode.FLYING, GOOD, [TERMINATE], Mode.TERMINATED, "terminate command"),
    (Mode.FLYING, GOOD, [DISARM], Mode.DISARMED, "disarm command"),                # landed: off
    (Mode.FLYING, AIRBORNE, [DISARM], Mode.FAILSAFE, "disarm command in flight: landing"),
    (Mode.FLYING, SINKING, [DISARM], Mode.FAILSAFE, "disarm command in flight: landing"),
    (Mode.FLYING, STALE, [DISARM], Mode.FAILSAFE, "disarm command in flight: landing"),  # a prediction
    (Mode.FLYING, AIRBORNE, [DISARM, ARM], Mode.FAILSAFE, "disarm command in flight: landing"),
    (Mode.DISARMED, GOOD, [DISARM, ARM], Mode.DISARMED, "arm refused: a disarm or terminate in the same"),
    (Mode.FLYING, GOOD, [ARM], Mode.FLYING, None),
    (Mode.FLYING, GOOD, ["takeoff", "", "arm"], Mode.FLYING, None),
    (Mode.FAILSAFE, GOOD, [DISARM], Mode.DISARMED, "disarm command"),              # landed: off
    (Mode.FAILSAFE, AIRBORNE, [DISARM], Mode.FAILSAFE, "disarm command in flight: landing"),
    (Mode.FAILSAFE, AIRBORNE, [DISARM, ARM, ARM], Mode.FAILSAFE, "disarm command in flight: landing"),
    (Mode.FAILSAFE, GOOD, [TERMINATE], Mode.TERMINATED, "terminate command"),
    (Mode.FAILSAFE, AIRBORNE, [], Mode.FAILSAFE, None),                 # a good pose in the air goes on
    (Mode.FAILSAFE, GOOD, [], Mode.DISARMED, "landed: motors off"),     # on the ground it ends
    (Mode.FAILSAFE, TILTED_FLY, [], Mode.TERMINATED, "attitude beyond the limit"),
    (Mode.TERMINATED, GOOD, [ARM], Mode.TERMINATED, "arm refused: terminated"),
    (Mode.TERMINATED, GOOD, [DISARM], Mode.TERMINATED, None),
    (Mode.TERMINATED, TILTED_FLY, [], Mode.TERMINATED, None),
]


def words(commands) -> str:
    return "+".join(c.value if isinstance(c, Command) else repr(c) for c in commands) or "none"


@pytest.mark.parametrize("start, state, commands, expected, reason", TABLE,
                         ids=[f"{r[0].name}-{words(r[2])}-{r[3].name}-{i}" for i, r in enumerate(TABLE)])
def test_each_transition_of_the_table(vehicle, start, state, commands, expected, reason):
    sup, t = supervisor_in(start, vehicle)
    decision = sup.update(t, estimate(t, **state), commands)
    assert decision.mode is expected is sup.mode
    if reason is None:
        assert decision.transitions == ()
    else:
        last = decision.transitions[-1]
        assert last.reason.startswith(reason) and last.t == t
        assert last.from_mode is decision.transitions[0].from_mode is start and last.to_mode is expected
    assert decision.run_policy == (expected is Mode.FLYING)
    assert decision.motors_off == (expected in (Mode.DISARMED, Mode.TERMINATED))


def test_unknown_commands_are_counted_and_change_nothing(vehicle):
    sup, t = supervisor_in(Mode.FLYING, vehicle)
    sup.update(t, estimate(t), ["takeoff", "", 7, None])
    assert sup.rejected_commands == 4 and sup.mode is Mode.FLYING


def test_plain_words_are_not_commands_and_are_counted(vehicle):
    sup = Supervisor(default_config(), vehicle, PERIOD)
    decision = sup.update(0.0, estimate(), ["arm", "terminate"])
    assert decision.mode is Mode.DISARMED and decision.transitions == () and sup.rejected_commands == 2


C = Condition


@pytest.mark.parametrize("state, config, now, expected", [
    (GOOD, {}, 0.0, C.POSE_FRESH),
    (STALE, {}, 0.0, C(0)),                                          # a prediction: neither fresh nor lost
    (LOST, {}, 0.0, C.POSE_LOST),
    (INVALID, {}, 0.0, C.POSE_LOST),
    (TILTED_FLY, {}, 0.0, C.POSE_FRESH | C.TILTED),
    ({"euler": (math.nan, 0.0, 0.0)}, {}, 0.0, C.POSE_FRESH | C.TILTED),
    ({**TILTED_FLY, **STALE}, {}, 0.0, C(0)),                        # tilt is not judged on a prediction
    (OUTSIDE, {}, 0.0, C.POSE_FRESH | C.OUTSIDE_GEOFENCE),
    ({**OUTSIDE, **STALE}, {}, 0.0, C(0)),
    (GOOD, {}, 0.02, C.POSE_FRESH | C.SPIN_UP_DONE),
    (GOOD, {"spin_up_s": 0.1}, 0.08, C.POSE_FRESH),
    (GOOD, {"failsafe": {"action": "descend", "thrust_fraction": 0.9, "seconds": 1.0}}, 1.0,
     C.POSE_FRESH | C.SPIN_UP_DONE | C.DESCENT_DONE),
    (GOOD, {"failsafe": {"action": "cut"}}, 0.0, C.POSE_FRESH | C.FAILSAFE_CUT),
])
def test_the_conditions_of_a_tick(vehicle, state, config, now, expected):
    sup = Supervisor(default_config(**config), vehicle, PERIOD)
    assert sup.conditions(now, estimate(now, **state)) == expected


def test_the_pose_age_given_to_update_overrides_the_estimates_own(vehicle):
    sup = Supervisor(default_config(), vehicle, PERIOD)
    assert sup.conditions(0.0, estimate(), pose_age_s=0.6) == C.POSE_LOST


def test_a_tick_without_a_transition_records_nothing_and_reuses_its_decision(vehicle):
    sup, t = supervisor_in(Mode.FLYING, vehicle)
    since, count = sup.since_s, len(sup.transitions)
    first = sup.update(t, estimate(t))
    assert sup.update(t + PERIOD, estimate(t + PERIOD)) is first
    assert first.transitions == () and sup.since_s == since and len(sup.transitions) == count


def test_a_refused_arm_is_recorded_without_restarting_the_modes_clock(vehicle):
    sup, t = supervisor_in(Mode.TERMINATED, vehicle)
    since = sup.since_s
    decision = sup.update(t + 1.0, estimate(t + 1.0), [ARM])
    assert [(tr.from_mode, tr.to_mode) for tr in decision.transitions] == [(Mode.TERMINATED, Mode.TERMINATED)]
    assert sup.since_s == since and sup.refusals == 1


@pytest.mark.parametrize("start, state, reason", [
    (Mode.ARMED, LOST, "pose lost while armed (age 0.600 s)"),
    (Mode.FLYING, LOST, "pose lost for 0.600 s (limit 0.5 s)"),
    (Mode.FLYING, OUTSIDE, "outside the geofence (x; at 3.50, 0.00, -1.00 m)"),
    (Mode.FLYING, TILTED_FLY, "attitude beyond the limit: roll 0.000 rad, pitch -1.300 rad (limit 1.2 rad)"),
    (Mode.DISARMED, STALE, "arm refused: no fresh pose (age 0.100 s, limit 0.040 s)"),
    (Mode.DISARMED, TILTED_ARM, "arm refused: not level: roll 0.300 rad, pitch 0.000 rad (limit 0.2 rad)"),
])
def test_the_reason_of_a_transition_names_the_numbers(vehicle, start, state, reason):
    sup, t = supervisor_in(start, vehicle)
    decision = sup.update(t, estimate(t, **state), [ARM] if start is Mode.DISARMED else [])
    assert decision.transitions[-1].reason == reason


def test_a_descent_of_no_time_ends_on_the_tick_it_begins(vehicle):
    sup, t = supervisor_in(Mode.FLYING, vehicle, failsafe={"action": "descend", "thrust_fraction": 0.9,
                                                           "seconds": 0.0})
    decision = sup.update(t, estimate(t, **OUTSIDE))
    assert [(tr.to_mode, tr.reason) for tr in decision.transitions] == [
        (Mode.FAILSAFE, "outside the geofence (x; at 3.50, 0.00, -1.00 m)"),
        (Mode.DISARMED, "failsafe: descent of 0.0 s done")]


def test_armed_idles_for_the_spin_up_then_flies_the_policy(vehicle):
    sup, t = supervisor_in(Mode.ARMED, vehicle, spin_up_s=0.1)
    t0 = sup.since_s
    modes = []
    for k in range(8):
        now = t0 + PERIOD * (k + 1)
        decision = sup.update(now, estimate(now))
        modes.append(decision.mode)
        if decision.mode is Mode.ARMED:
            np.testing.assert_array_equal(decision.override, [vehicle.actuator.min] * 4)
            assert not decision.run_policy
    assert modes.index(Mode.FLYING) == 4                                # at t0 + 0.1 s


def test_the_pose_timeout_is_two_control_periods_or_two_mocap_frames_unless_configured(vehicle):
    assert Supervisor(default_config(), vehicle, 0.02).pose_timeout_s == pytest.approx(0.04)
    assert Supervisor(default_config(), vehicle, 0.004).pose_timeout_s == pytest.approx(0.02)
    fast_mocap = default_config(mocap={"rate_hz": 250})
    assert Supervisor(fast_mocap, vehicle, 0.004).pose_timeout_s == pytest.approx(0.008)
    assert Supervisor(default_config(pose_timeout_s=0.1), vehicle, 0.004).pose_timeout_s == 0.1


def fly_through_a_dropout(sup: Supervisor, t: float, seconds: float) -> tuple[list[Decision], float]:
    """Ticks without a pose for `seconds`, then with poses again for 0.2 s."""
    decisions, t_lost = [], t
    for k in range(int(round((seconds + 0.2) / PERIOD))):
        now = t + k * PERIOD
        age = now - t_lost if now - t < seconds else 0.0
        decisions.append(sup.update(now, estimate(now, position=(0.0, 0.0, -1.0), age=age)))
    return decisions, t + len(decisions) * PERIOD


def test_a_pose_returning_before_the_failsafe_timeout_recovers_without_a_transition(vehicle):
    sup, t = supervisor_in(Mode.FLYING, vehicle)
    decisions, _ = fly_through_a_dropout(sup, t, 0.3)
    assert all(d.mode is Mode.FLYING and d.run_policy and not d.transitions for d in decisions)
    predicted = [d.predicted for d in decisions]
    assert predicted[:3] == [False, False, False] and predicted[3] is True     # age 0.06 > 0.04
    assert predicted[-10:] == [False] * 10 and sup.predicted_ticks == sum(predicted)


def test_a_long_dropout_descends_at_the_fixed_thrust_for_the_set_time_then_disarms(vehicle):
    sup, t = supervisor_in(Mode.FLYING, vehicle, failsafe={"action": "descend", "thrust_fraction": 0.9,
                                                           "seconds": 1.0})
    decisions = [sup.update(t + k * PERIOD, estimate(t + k * PERIOD, age=k * PERIOD)) for k in range(100)]
    modes = [d.mode for d in decisions]
    start = modes.index(Mode.FAILSAFE)
    assert start * PERIOD == pytest.approx(0.52)                            # first tick with age > 0.5 s
    end = modes.index(Mode.DISARMED)
    assert (end - start) * PERIOD == pytest.approx(1.0)
    descent = decisions[start].override
    thrust = vehicle.actuator.thrust(descent)
    np.testing.assert_allclose(thrust, 0.9 * vehicle.mass_kg * vehicle.gravity_mps2 / 4)
    np.testing.assert_allclose(descent, vehicle.hover_command() * math.sqrt(0.9))
    assert all(d.override is descent and not d.run_policy for d in decisions[start:end])
    assert decisions[end].motors_off and decisions[end].override is None
    reasons = [(tr.from_mode, tr.to_mode) for tr in sup.transitions]
    assert reasons == [(Mode.DISARMED, Mode.ARMED), (Mode.ARMED, Mode.FLYING), (Mode.FLYING, Mode.FAILSAFE),
                       (Mode.FAILSAFE, Mode.DISARMED)]
    with pytest.raises(ValueError):
        descent[0] = 0.0                                                    # shared, so read-only


def test_a_cut_failsafe_turns_the_motors_off_on_the_same_tick(vehicle):
    sup, t = supervisor_in(Mode.FLYING, vehicle, failsafe={"action": "cut"})
    decision = sup.update(t, estimate(t, **OUTSIDE))
    assert decision.mode is Mode.DISARMED and decision.motors_off
    assert [(tr.from_mode, tr.to_mode) for tr in decision.transitions] == [
        (Mode.FLYING, Mode.FAILSAFE), (Mode.FAILSAFE, Mode.DISARMED)]
    assert decision.transitions[1].reason == "failsafe: motors cut"


@pytest.mark.parametrize("state, commands, steps", [
    (GOOD, [DISARM, ARM], [
        (Mode.FLYING, Mode.DISARMED, "disarm command"),
        (Mode.DISARMED, Mode.DISARMED, "arm refused: a disarm or terminate in the same tick")]),
    (AIRBORNE, [TERMINATE, ARM], [
        (Mode.FLYING, Mode.TERMINATED, "terminate command"),
        (Mode.TERMINATED, Mode.TERMINATED, "arm refused: terminated: restart the runtime")]),
    (AIRBORNE, [ARM, DISARM, ARM, ARM], [(Mode.FLYING, Mode.FAILSAFE, "disarm command in flight: landing, "
                                                                      "motors off on the ground")]),
])
def test_a_stop_and_an_arm_in_one_tick_never_leave_the_motors_running(vehicle, state, commands, steps):
    sup, t = supervisor_in(Mode.FLYING, vehicle)
    decision = sup.update(t, estimate(t, **state), commands)
    assert [(tr.from_mode, tr.to_mode, tr.reason) for tr in decision.transitions] == steps
    assert decision.mode is steps[-1][1] and not decision.run_policy


@pytest.mark.parametrize("failsafe", [{"action": "cut"}, {"action": "descend", "thrust_fraction": 0.9,
                                                                 "seconds": 3.0}])
def test_a_disarm_in_flight_lands_without_cutting_and_turns_the_motors_off_at_touchdown(vehicle, failsafe):
    sup, t = supervisor_in(Mode.FLYING, vehicle, failsafe=failsafe)
    decision = sup.update(t, estimate(t, **AIRBORNE), [DISARM])
    assert decision.mode is Mode.FAILSAFE and not decision.motors_off
    assert decision.override is sup.landing.command                     # flown, whatever the action
    heights = np.linspace(1.0, 0.02, 40)
    for k, h in enumerate(heights[1:], start=1):                        # sinking at 1.2 m/s
        now = t + k * PERIOD
        decision = sup.update(now, estimate(now, position=(0.0, 0.0, -h), velocity=(0.0, 0.0, 1.2)))
        assert decision.mode is Mode.FAILSAFE, h
    now = t + len(heights) * PERIOD                                      # at rest on the ground
    decision = sup.update(now, estimate(now))
    assert decision.mode is Mode.DISARMED and decision.motors_off
    assert decision.transitions[-1].reason == "landed: motors off"


def test_a_disarm_in_flight_without_a_pose_still_ends_on_the_predicted_touchdown(vehicle):
    """0.98 m up, sinking at descent_rate_mps (0.7 m/s) on the model's prediction, then resting
    touchdown_s (1 s) on the floor: off after about 3 s, well before land_timeout_s."""
    sup, t = supervisor_in(Mode.FLYING, vehicle, failsafe={"action": "cut"})
    sup.update(t, estimate(t, **AIRBORNE), [DISARM])
    modes = [sup.update(t + k * PERIOD, estimate(t + k * PERIOD, **AIRBORNE, age=k * PERIOD)).mode
             for k in range(1, 400)]
    end = modes.index(Mode.DISARMED) + 1
    assert 0.98 / 0.7 + 1.0 <= end * PERIOD <= 4.0 and set(modes[:end - 1]) == {Mode.FAILSAFE}
    assert sup.transitions[-1].reason == "touchdown on the predicted state: motors off"


def test_a_cut_failsafe_after_a_commanded_landing_cuts_again(vehicle):
    sup, t = supervisor_in(Mode.FLYING, vehicle, failsafe={"action": "cut"})
    sup.update(t, estimate(t), [DISARM])                                # landed: off at once
    sup.update(t + PERIOD, estimate(t + PERIOD), [ARM])
    for k in range(2, 5):
        sup.update(t + k * PERIOD, estimate(t + k * PERIOD))
    assert sup.mode is Mode.FLYING
    decision = sup.update(t + 5 * PERIOD, estimate(t + 5 * PERIOD, **OUTSIDE))
    assert decision.mode is Mode.DISARMED and decision.transitions[-1].reason == "failsafe: motors cut"


def test_arming_refusals_name_the_reason_and_are_counted(vehicle):
    sup = Supervisor(default_config(), vehicle, PERIOD)
    assert sup.arming_refusal(estimate()) is None
    assert sup.arming_refusal(estimate(), driver_healthy=False) == "driver not healthy"
    decision = sup.update(0.0, estimate(), [ARM], driver_healthy=False)
    assert decision.mode is Mode.DISARMED
    assert decision.transitions[0].reason == "arm refused: driver not healthy"
    refusal = "policy: metadata vehicle_sha256 ..."
    mismatch = Supervisor(default_config(), vehicle, PERIOD, arm_refusal=refusal)
    decision = mismatch.update(0.0, estimate(), [ARM])
    assert decision.transitions[0].reason == "arm refused: policy: metadata vehicle_sha256 ..."
    assert mismatch.refusals == 1 and mismatch.report()["last_refusal"].startswith("policy")


def test_terminated_stays_until_an_explicit_reset(vehicle):
    sup, t = supervisor_in(Mode.TERMINATED, vehicle)
    for k in range(5):
        assert sup.update(t + k * PERIOD, estimate(), [DISARM]).mode is Mode.TERMINATED
    sup.reset(t + 1.0)
    assert sup.mode is Mode.DISARMED and sup.transitions[-1].reason == "reset after termination"
    assert sup.update(t + 1.02, estimate(), [ARM]).mode is Mode.ARMED


def test_transitions_are_plain_data_for_logs_and_status(vehicle):
    sup, t = supervisor_in(Mode.FLYING, vehicle)
    plain = [tr.to_dict() for tr in sup.transitions]
    assert plain[0] == {"t": 0.0, "from_mode": "DISARMED", "to_mode": "ARMED", "mode": "ARMED",
                        "reason": "arm command: checks passed"}
    assert "DISARMED -> ARMED" in str(sup.transitions[0])
    assert sup.report()["mode"] == "FLYING" and sup.report()["transitions"] == 2


def test_an_update_is_cheap(vehicle):
    sup, t = supervisor_in(Mode.FLYING, vehicle)
    state = estimate(t, position=(0.0, 0.0, -1.0))
    start = time.process_time()
    for k in range(5000):
        sup.update(t + k * PERIOD, state)
    assert (time.process_time() - start) / 5000 < 30e-6
