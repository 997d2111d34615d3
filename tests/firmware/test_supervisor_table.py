"""The supervisor's transition table (firmware_py.supervisor.next_rule) on its own: every mode
against every condition, the conjunctions a rule needs and the priorities between rules, each
against an expectation written out here."""

from __future__ import annotations

import pytest

from firmware_py.supervisor import Condition, Mode, Reason, next_rule

C, R = Condition, Reason
DISARMED, ARMED, FLYING, FAILSAFE, TERMINATED = (Mode.DISARMED, Mode.ARMED, Mode.FLYING, Mode.FAILSAFE,
                                                 Mode.TERMINATED)
STAY = None
"""No rule fires: the mode stays."""

SINGLE: dict[Mode, dict[Condition, tuple[Mode, Reason]]] = {
    DISARMED: {
        C.TERMINATE_COMMAND: (TERMINATED, R.TERMINATE_COMMAND),
        C.ARM_COMMAND: (ARMED, R.ARM_ACCEPTED),
    },
    ARMED: {
        C.TERMINATE_COMMAND: (TERMINATED, R.TERMINATE_COMMAND),
        C.DISARM_COMMAND: (DISARMED, R.DISARM_COMMAND),
        C.POSE_LOST: (DISARMED, R.POSE_LOST_WHILE_ARMED),
        C.SPIN_UP_DONE: (FLYING, R.SPIN_UP_DONE),
    },
    FLYING: {                                             # a disarm in the air lands, never cuts
        C.TERMINATE_COMMAND: (TERMINATED, R.TERMINATE_COMMAND),
        C.DISARM_COMMAND: (FAILSAFE, R.DISARM_IN_FLIGHT),
        C.POSE_LOST: (FAILSAFE, R.POSE_LOST),
        C.GROUND_SILENT: (FAILSAFE, R.GROUND_SILENT),         # a silent ground station lands
    },
    FAILSAFE: {                                           # a lost pose changes nothing: the descent completes
        C.TERMINATE_COMMAND: (TERMINATED, R.TERMINATE_COMMAND),
        C.DISARM_COMMAND: (FAILSAFE, R.DISARM_IN_FLIGHT),         # recorded; the descent goes on
        C.FAILSAFE_CUT: (DISARMED, R.MOTORS_CUT),
        C.DESCENT_DONE: (DISARMED, R.DESCENT_DONE),
        C.LANDED: (DISARMED, R.LANDED),                           # any failsafe ends on the ground
        C.POSE_RECOVERED: (FLYING, R.POSE_RECOVERED),
        C.TOUCHDOWN: (DISARMED, R.TOUCHDOWN),
    },
    TERMINATED: {
        C.ARM_COMMAND: (TERMINATED, R.ARM_REFUSED),
        C.RESET_REQUEST: (DISARMED, R.RESET),
    },
}
"""What each condition alone does in each mode; a condition not listed for a mode (and no
condition at all) leaves the mode as it is. Tilt and geofence are judged on a fresh pose
only, so alone they change nothing (COMBINED has them with POSE_FRESH)."""

COMBINED: list[tuple[Condition, dict[Mode, tuple[Mode, Reason] | None]]] = [
    # conditions a rule needs together
    (C.ARM_COMMAND | C.ARMING_BLOCKED, {
        DISARMED: (DISARMED, R.ARM_REFUSED), ARMED: STAY, FLYING: STAY, FAILSAFE: STAY,
        TERMINATED: (TERMINATED, R.ARM_REFUSED)}),
    (C.POSE_FRESH | C.TILTED, {
        DISARMED: STAY, ARMED: (TERMINATED, R.TILTED), FLYING: (TERMINATED, R.TILTED),
        FAILSAFE: (TERMINATED, R.TILTED), TERMINATED: STAY}),
    (C.POSE_FRESH | C.OUTSIDE_GEOFENCE, {
        DISARMED: STAY, ARMED: (DISARMED, R.OUTSIDE_GEOFENCE), FLYING: (FAILSAFE, R.OUTSIDE_GEOFENCE),
        FAILSAFE: STAY, TERMINATED: STAY}),
    # commands before the pose; terminate before disarm before arm
    (C.DISARM_COMMAND | C.POSE_FRESH | C.TILTED, {
        DISARMED: STAY, ARMED: (DISARMED, R.DISARM_COMMAND), FLYING: (FAILSAFE, R.DISARM_IN_FLIGHT),
        FAILSAFE: (FAILSAFE, R.DISARM_IN_FLIGHT), TERMINATED: STAY}),
    # a disarm turns the motors off only on the ground; a commanded landing ends at touchdown
    (C.DISARM_COMMAND | C.LANDED, {
        DISARMED: STAY, ARMED: (DISARMED, R.DISARM_COMMAND), FLYING: (DISARMED, R.DISARM_COMMAND),
        FAILSAFE: (DISARMED, R.DISARM_COMMAND), TERMINATED: STAY}),
    (C.LANDED | C.POSE_RECOVERED | C.FAILSAFE_CUT | C.TOUCHDOWN | C.DESCENT_DONE | C.POSE_FRESH, {
        DISARMED: STAY, ARMED: STAY, FLYING: STAY, FAILSAFE: (DISARMED, R.LANDED), TERMINATED: STAY}),
    # a pose back resumes before the cut, the touchdown or the time-out; the touchdown before the time-out
    (C.POSE_RECOVERED | C.FAILSAFE_CUT | C.TOUCHDOWN | C.DESCENT_DONE, {
        DISARMED: STAY, ARMED: STAY, FLYING: STAY, FAILSAFE: (FLYING, R.POSE_RECOVERED), TERMINATED: STAY}),
    (C.TOUCHDOWN | C.DESCENT_DONE, {
        DISARMED: STAY, ARMED: STAY, FLYING: STAY, FAILSAFE: (DISARMED, R.TOUCHDOWN), TERMINATED: STAY}),
    # a tumble (judged on a fresh pose) terminates wherever the motors run; the instant tilt limit first
    (C.POSE_FRESH | C.TUMBLED, {
        DISARMED: STAY, ARMED: (TERMINATED, R.TUMBLED), FLYING: (TERMINATED, R.TUMBLED),
        FAILSAFE: (TERMINATED, R.TUMBLED), TERMINATED: STAY}),
    (C.POSE_FRESH | C.TILTED | C.TUMBLED, {
        DISARMED: STAY, ARMED: (TERMINATED, R.TILTED), FLYING: (TERMINATED, R.TILTED),
        FAILSAFE: (TERMINATED, R.TILTED), TERMINATED: STAY}),
    (C.POSE_FRESH | C.TUMBLED | C.POSE_LOST | C.LANDED | C.GROUND_SILENT | C.POSE_RECOVERED, {
        DISARMED: STAY, ARMED: (TERMINATED, R.TUMBLED), FLYING: (TERMINATED, R.TUMBLED),
        FAILSAFE: (TERMINATED, R.TUMBLED), TERMINATED: STAY}),
    # silence lands after a lost pose and the geofence have had their say
    (C.GROUND_SILENT | C.POSE_LOST, {
        DISARMED: STAY, ARMED: (DISARMED, R.POSE_LOST_WHILE_ARMED), FLYING: (FAILSAFE, R.POSE_LOST),
        FAILSAFE: STAY, TERMINATED: STAY}),
    (C.GROUND_SILENT | C.POSE_FRESH | C.OUTSIDE_GEOFENCE, {
        DISARMED: STAY, ARMED: (DISARMED, R.OUTSIDE_GEOFENCE), FLYING: (FAILSAFE, R.OUTSIDE_GEOFENCE),
        FAILSAFE: STAY, TERMINATED: STAY}),
    (C.GROUND_SILENT | C.DISARM_COMMAND | C.LANDED, {
        DISARMED: STAY, ARMED: (DISARMED, R.DISARM_COMMAND), FLYING: (DISARMED, R.DISARM_COMMAND),
        FAILSAFE: (DISARMED, R.DISARM_COMMAND), TERMINATED: STAY}),
    (C.TERMINATE_COMMAND | C.DISARM_COMMAND | C.ARM_COMMAND, {
        DISARMED: (TERMINATED, R.TERMINATE_COMMAND), ARMED: (TERMINATED, R.TERMINATE_COMMAND),
        FLYING: (TERMINATED, R.TERMINATE_COMMAND), FAILSAFE: (TERMINATED, R.TERMINATE_COMMAND),
        TERMINATED: (TERMINATED, R.ARM_REFUSED)}),
    # tilt before loss, loss before the geofence, the geofence before the spin-up
    (C.POSE_FRESH | C.TILTED | C.POSE_LOST | C.OUTSIDE_GEOFENCE, {
        DISARMED: STAY, ARMED: (TERMINATED, R.TILTED), FLYING: (TERMINATED, R.TILTED),
        FAILSAFE: (TERMINATED, R.TILTED), TERMINATED: STAY}),
    (C.POSE_LOST | C.POSE_FRESH | C.OUTSIDE_GEOFENCE | C.SPIN_UP_DONE, {
        DISARMED: STAY, ARMED: (DISARMED, R.POSE_LOST_WHILE_ARMED), FLYING: (FAILSAFE, R.POSE_LOST),
        FAILSAFE: STAY, TERMINATED: STAY}),
    (C.POSE_FRESH | C.OUTSIDE_GEOFENCE | C.SPIN_UP_DONE, {
        DISARMED: STAY, ARMED: (DISARMED, R.OUTSIDE_GEOFENCE), FLYING: (FAILSAFE, R.OUTSIDE_GEOFENCE),
        FAILSAFE: STAY, TERMINATED: STAY}),
    # the cut before the descent; a quiet tick with every clock condition
    (C.FAILSAFE_CUT | C.DESCENT_DONE, {
        DISARMED: STAY, ARMED: STAY, FLYING: STAY, FAILSAFE: (DISARMED, R.MOTORS_CUT), TERMINATED: STAY}),
    (C.POSE_FRESH | C.SPIN_UP_DONE | C.FAILSAFE_CUT | C.DESCENT_DONE, {
        DISARMED: STAY, ARMED: (FLYING, R.SPIN_UP_DONE), FLYING: STAY, FAILSAFE: (DISARMED, R.MOTORS_CUT),
        TERMINATED: STAY}),
]
"""Conditions a rule needs together, and which rule wins when several could fire."""


SINGLE_CASES = [pytest.param(mode, condition, SINGLE[mode].get(condition, STAY),
                             id=f"{mode.name}-{condition!r}")
                for mode in Mode for condition in (C(0), *Condition)]
COMBINED_CASES = [pytest.param(mode, conditions, outcome, id=f"{mode.name}-{conditions!r}")
                  for conditions, row in COMBINED for mode, outcome in row.items()]


def outcome_of(mode: Mode, conditions: Condition):
    rule = next_rule(mode, conditions)
    return None if rule is None else (rule.to, rule.reason)


def test_the_combined_expectations_name_every_mode():
    assert all(list(row) == list(Mode) for _, row in COMBINED)


@pytest.mark.parametrize("mode, conditions, expected", SINGLE_CASES)
def test_each_condition_alone_in_each_mode(mode, conditions, expected):
    assert outcome_of(mode, conditions) == expected


@pytest.mark.parametrize("mode, conditions, expected", COMBINED_CASES)
def test_conditions_together_and_the_rule_that_wins(mode, conditions, expected):
    assert outcome_of(mode, conditions) == expected


@pytest.mark.parametrize("mode", [DISARMED, ARMED, FLYING, FAILSAFE])
def test_terminate_wins_over_every_combination_of_the_other_conditions(mode):
    terminate = int(C.TERMINATE_COMMAND)
    others = [int(c) for c in Condition if c is not C.TERMINATE_COMMAND]
    assert terminate == 1 and others == [2 ** i for i in range(1, len(others) + 1)]
    for subset in range(2 ** len(others)):           # every combination of the others, as plain ints
        rule = next_rule(mode, terminate | subset << 1)
        assert (rule.to, rule.reason) == (TERMINATED, R.TERMINATE_COMMAND), Condition(terminate | subset << 1)


def test_plain_ints_and_condition_flags_find_the_same_rule():
    assert outcome_of(FLYING, int(C.POSE_LOST)) == outcome_of(FLYING, C.POSE_LOST) == (FAILSAFE, R.POSE_LOST)
