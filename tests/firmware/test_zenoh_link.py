"""The runtime's Zenoh link between two real sessions on loopback tcp, peer mode, no multicast
scouting (firmware_py.zenoh_link)."""

from __future__ import annotations

import json
import math
import queue
import struct
import time

import pytest
import zenoh

from firmware_py.config import ZenohConfig
from firmware_py.zenoh_link import (
    STATUS_KEYS,
    ZenohLink,
    check_endpoint,
    free_loopback_endpoint,
    open_session,
    zenoh_config,
)
from wire.messages import POSE, Command, encode_setpoint


@pytest.fixture(scope="module")
def sessions():
    """(the drone's session, listening; the ground's session, connected to it)."""
    endpoint = free_loopback_endpoint()
    drone = open_session(ZenohConfig(mode="peer", listen=(endpoint,)))
    ground = open_session({"mode": "peer", "connect": [endpoint]})
    yield drone, ground
    ground.close()
    drone.close()


@pytest.fixture
def link(sessions, request):
    drone, _ = sessions
    link = ZenohLink(drone, "drone1", key_prefix=request.node.name[-20:])
    yield link
    link.close()


def pose(frame: int, x: float = 0.0) -> bytes:
    return POSE.pack(1_000_000 * frame, frame, x, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0)


def wait_for(condition, what, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


def routed(ground, link, key, payload, counter):
    """Put `payload` until the link has counted it (the route takes a moment to form), then
    wait until no probe is still on its way: the counter has stood still for 0.25 s. More
    than one probe may arrive, so tests count from the counter's value after this."""
    before = getattr(link.counters, counter)
    deadline = time.monotonic() + 5
    while getattr(link.counters, counter) == before:
        assert time.monotonic() < deadline, f"nothing arrived on {key}"
        ground.put(key, payload)
        time.sleep(0.02)
    seen, still = getattr(link.counters, counter), time.monotonic()
    while time.monotonic() - still < 0.25:
        time.sleep(0.01)
        if getattr(link.counters, counter) != seen:
            seen, still = getattr(link.counters, counter), time.monotonic()


def deliver(ground, key, payloads):
    """Put each payload, blocking rather than dropping when the queue is full (the default drops)."""
    for payload in payloads:
        ground.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)


def test_an_endpoint_must_read_protocol_slash_address():
    for endpoint in ("192.168.1.20:7447", "", "tcp/", "TCP/1.2.3.4:5", 7447):
        with pytest.raises(ValueError, match="PROTOCOL/ADDRESS"):
            zenoh_config("peer", connect=[endpoint])
    assert check_endpoint("tcp/192.168.1.20:7447") == "tcp/192.168.1.20:7447"


def test_the_config_is_explicit_and_refuses_bad_modes():
    config = json.loads(zenoh_config("peer", listen=["tcp/127.0.0.1:7447"]).get_json("scouting/multicast"))
    assert config["enabled"] is False
    with pytest.raises(ValueError, match="'router'"):
        zenoh_config("router")
    with pytest.raises(ValueError, match="connect"):
        zenoh_config("client")


def test_poses_published_fast_leave_only_the_newest_to_take(sessions, link):
    _, ground = sessions
    key = link.keys["pose"]
    routed(ground, link, key, pose(0), "poses_received")
    assert link.take_pose() is not None
    start = link.counters.poses_received
    publisher = ground.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    for frame in range(1, 51):
        publisher.put(pose(frame, x=frame * 0.01))
    wait_for(lambda: link.counters.poses_received - start == 50, "50 poses")
    publisher.undeclare()
    payload, t_receive = link.take_pose()
    assert len(payload) == POSE.size and POSE.unpack(payload)[1] == 50
    assert POSE.unpack(payload)[2] == pytest.approx(0.5)
    assert 0 < time.monotonic() - t_receive < 5
    assert link.counters.poses_overwritten == 49
    assert link.take_pose() is None                            # taken once


def test_malformed_and_hostile_poses_are_counted_and_never_taken(sessions, link):
    _, ground = sessions
    key = link.keys["pose"]
    routed(ground, link, key, pose(0), "poses_received")       # the route exists before the test
    assert link.take_pose() is not None
    deliver(ground, key, (b"", pose(1)[:-1], pose(1) + b"\0", b"\xff" * (60 << 10)))   # under Zenoh's limit
    wait_for(lambda: link.counters.poses_rejected == 4, "4 rejected poses")
    assert link.take_pose() is None
    routed(ground, link, key, pose(7), "poses_received")       # and the link still works
    assert POSE.unpack(link.take_pose()[0])[1] == 7
    assert link.counters.rejected == 4 and link.counters.callback_errors == 0


def test_pose_sized_garbage_after_a_real_pose_never_displaces_it(sessions, link):
    _, ground = sessions
    key = link.keys["pose"]
    routed(ground, link, key, pose(0), "poses_received")
    assert link.take_pose() is not None
    nan, far, squashed = (POSE.pack(9, 9, math.nan, 0, 0, 1, 0, 0, 0), POSE.pack(9, 9, 2e3, 0, 0, 1, 0, 0, 0),
                          POSE.pack(9, 9, 0, 0, 0, 0.9, 0, 0, 0))
    deliver(ground, key, (pose(3), nan, far, squashed, b"\x00" * 67) * 5)
    wait_for(lambda: link.counters.poses_rejected == 20, "20 rejected poses")
    assert POSE.unpack(link.take_pose()[0])[1] == 3              # the real pose, not the garbage after it
    assert link.counters.poses_rejected_by_reason == {"size": 5, "not_finite": 5, "range": 5, "quaternion": 5}


def test_commands_arrive_in_order_and_anything_else_is_rejected(sessions, link):
    _, ground = sessions
    key = link.keys["command"]
    routed(ground, link, key, b"disarm", "commands_received")
    link.take_commands()
    received = link.counters.commands_received
    deliver(ground, key, (b"arm", b" terminate\n", b"ARM", b"arm!", b"\xff\xfe", b"arm" * 1000, b"", b"fly"))
    wait_for(lambda: link.counters.commands_received == received + 2, "the valid commands")
    wait_for(lambda: link.counters.commands_rejected == 6, "the rejected commands")
    assert link.take_commands() == [Command.ARM, Command.TERMINATE]
    assert link.take_commands() == []


def test_a_command_flood_never_pushes_out_a_terminate(sessions, request):
    drone, ground = sessions
    link = ZenohLink(drone, "drone2", key_prefix=request.node.name[-20:], command_limit=4)
    try:
        key = link.keys["command"]
        routed(ground, link, key, b"arm", "commands_received")
        link.take_commands()
        received, dropped = link.counters.commands_received, link.counters.commands_dropped
        deliver(ground, key, [b"arm"] * 10 + [b"terminate"] + [b"disarm"] * 10)
        wait_for(lambda: link.counters.commands_received == received + 21, "21 commands")
        taken = link.take_commands()
        assert len(taken) == 4 and Command.TERMINATE in taken
        assert link.counters.commands_dropped - dropped == 21 - 4
    finally:
        link.close()


def test_the_newest_valid_setpoint_is_kept_and_malformed_ones_are_counted(sessions, link):
    _, ground = sessions
    key = link.keys["setpoint"]
    routed(ground, link, key, encode_setpoint(1, (0.0, 0.0, -1.0)), "setpoints_received")
    received = link.counters.setpoints_received
    deliver(ground, key, [encode_setpoint(2, (1.5, -0.5, -2.0))])
    wait_for(lambda: link.counters.setpoints_received == received + 1, "the second setpoint")
    deliver(ground, key, (b"", encode_setpoint(3, (1, 2, 3))[:-1], struct.pack("<Q3d", 4, float("nan"), 0, 0),
                          struct.pack("<Q3d", 5, 0, float("inf"), 0), b"\0" * 100_000))
    wait_for(lambda: link.counters.setpoints_rejected == 5, "5 rejected setpoints")
    setpoint = link.latest_setpoint()
    assert (setpoint.stamp_ns, setpoint.position_ned) == (2, (1.5, -0.5, -2.0))


def test_status_arrives_as_json_with_the_spec_keys(sessions, link):
    drone, ground = sessions
    received: queue.Queue = queue.Queue()
    subscriber = ground.declare_subscriber(link.keys["status"],
                                           lambda sample: received.put(sample.payload.to_bytes()))
    status = {"mode": "FLYING", "t": 12.5, "pose_age_s": 0.011, "tick_p99_ms": 0.31,
              "rejected_messages": 3, "estimate": float("nan")}
    try:
        deadline = time.monotonic() + 5
        while received.empty():
            assert time.monotonic() < deadline, "no status arrived"
            assert link.publish_status(status)
            time.sleep(0.02)
        decoded = json.loads(received.get().decode("utf-8"))
    finally:
        subscriber.undeclare()
    for key in STATUS_KEYS:
        assert decoded[key] == status[key], key
    assert decoded["estimate"] is None                         # JSON has no NaN
    with pytest.raises(ValueError, match="tick_p99_ms"):
        link.publish_status({"mode": "ARMED", "t": 0, "pose_age_s": 0, "rejected_messages": 0})


def test_a_status_that_cannot_be_sent_is_counted_not_raised(sessions, link):
    status = dict.fromkeys(STATUS_KEYS, 0) | {"bad": object()}
    assert link.publish_status(status) is False and link.counters.status_errors == 1
