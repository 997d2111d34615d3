"""The command inbox (firmware_py.zenoh_link.CommandInbox): bounded, ordered, and never full
enough to drop the operator's stop."""

from __future__ import annotations

import threading

from firmware_py.zenoh_link import CommandInbox
from wire.messages import Command

ARM, DISARM, TERMINATE = Command.ARM, Command.DISARM, Command.TERMINATE


def test_commands_come_out_in_the_order_they_went_in():
    inbox = CommandInbox(limit=8)
    for command in (ARM, DISARM, ARM, TERMINATE):
        assert inbox.put(command)
    assert inbox.take() == [ARM, DISARM, ARM, TERMINATE] and inbox.take() == []


def test_a_full_inbox_drops_a_new_arm_and_counts_it():
    inbox = CommandInbox(limit=3)
    assert [inbox.put(ARM) for _ in range(5)] == [True, True, True, False, False]
    assert inbox.take() == [ARM] * 3 and inbox.dropped == 2


def test_an_inbox_full_of_arms_keeps_the_operators_disarm():
    inbox = CommandInbox(limit=4)
    for _ in range(4):
        inbox.put(ARM)
    assert inbox.put(DISARM)
    for _ in range(10):
        inbox.put(ARM)
    assert inbox.take() == [ARM, ARM, ARM, DISARM] and inbox.dropped == 11


def test_a_terminate_pushes_out_an_arm_before_a_disarm():
    inbox = CommandInbox(limit=3)
    for command in (DISARM, ARM, DISARM):
        inbox.put(command)
    assert inbox.put(TERMINATE)
    assert inbox.take() == [DISARM, DISARM, TERMINATE]


def test_a_stop_pushes_out_a_lower_stop_only_when_no_arm_is_left():
    inbox = CommandInbox(limit=2)
    for command in (DISARM, DISARM):
        inbox.put(command)
    assert not inbox.put(DISARM)                        # a disarm is already queued
    assert inbox.put(TERMINATE) and inbox.put(TERMINATE)
    assert not inbox.put(TERMINATE)
    assert inbox.take() == [TERMINATE, TERMINATE] and inbox.dropped == 4


def test_a_links_own_entries_travel_with_their_commands_rank():
    inbox = CommandInbox(limit=2)
    inbox.put(ARM, ("arm", "gcs-1"))
    inbox.put(ARM, ("arm", "gcs-2"))
    assert inbox.put(DISARM, ("disarm", "gcs-3"))
    assert inbox.take() == [("arm", "gcs-2"), ("disarm", "gcs-3")]


def test_a_flood_of_arms_from_threads_never_drops_a_stop():
    inbox = CommandInbox(limit=16)
    start = threading.Barrier(4)

    def flood() -> None:
        start.wait(timeout=5)
        for _ in range(2000):
            inbox.put(ARM)

    threads = [threading.Thread(target=flood) for _ in range(3)]
    for thread in threads:
        thread.start()
    start.wait(timeout=5)
    stops = [inbox.put(DISARM if k % 2 else TERMINATE) for k in range(8)]
    for thread in threads:
        thread.join(timeout=10)
    taken = inbox.take()
    assert all(stops) and len(taken) == 16
    assert taken.count(DISARM) == 4 and taken.count(TERMINATE) == 4
