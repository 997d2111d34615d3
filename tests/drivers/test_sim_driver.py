"""sim:// publishes sitl/<body>/motors ('<Q4d') over Zenoh, peer mode, explicit loopback
endpoints, no multicast scouting (drivers.sim)."""

from __future__ import annotations

import queue
import struct
import time

import pytest
import zenoh

from drivers import open_driver
from drivers.sim import peer_config
from firmware_py.zenoh_link import free_loopback_endpoint
from wire.messages import motors_key


@pytest.fixture(scope="module")
def sitl():
    """A subscriber session listening on loopback, like the SITL process: (endpoint, session)."""
    endpoint = free_loopback_endpoint()
    session = zenoh.open(peer_config(listen=[endpoint]))
    yield endpoint, session
    session.close()


def subscribe(session, key):
    received: queue.Queue = queue.Queue()
    subscriber = session.declare_subscriber(
        key, lambda sample: received.put((str(sample.key_expr), bytes(sample.payload.to_bytes()))))
    return subscriber, received


def until_routed(motors, received, speeds):
    """Write until the subscriber hears us (the route takes a moment), then drain."""
    deadline = time.monotonic() + 5
    while received.empty():
        assert time.monotonic() < deadline, "no sample reached the subscriber"
        motors.write(speeds)
        time.sleep(0.01)
    time.sleep(0.05)
    while not received.empty():
        received.get()


def next_sample(received):
    key, payload = received.get(timeout=2)
    return key, struct.unpack("<Q4d", payload), len(payload)


def test_motors_key_follows_spec_section_9_with_an_optional_prefix():
    assert motors_key("drone1") == "sitl/drone1/motors"
    assert motors_key("drone1", "lab") == "lab/sitl/drone1/motors"
    with pytest.raises(ValueError, match="rigid-body name"):
        motors_key("a/b")


def test_each_write_publishes_timestamp_and_four_speeds_in_40_bytes(sitl):
    endpoint, session = sitl
    subscriber, received = subscribe(session, "sitl/drone1/motors")
    clock = iter(range(10**9, 2 * 10**9, 1000)).__next__
    try:
        with open_driver(f"sim://drone1?connect={endpoint}", clock=clock) as motors:
            motors.arm()
            until_routed(motors, received, [400.0] * 4)
            motors.write([120.5, 300.25, 599.0, 740.0])
            key, (stamp, *omega), size = next_sample(received)
            assert (key, size) == ("sitl/drone1/motors", 40)
            assert omega == [120.5, 300.25, 599.0, 740.0]
            assert 10**9 < stamp < 2 * 10**9
            motors.write([50.0, 800.0, float("nan"), 400.0])           # clamped, NaN -> 0
            assert next_sample(received)[1][1:] == (100.0, 750.0, 0.0, 400.0)
            motors.disarm()
            assert next_sample(received)[1][1:] == (0.0, 0.0, 0.0, 0.0)
    finally:
        subscriber.undeclare()


def test_a_callers_session_is_used_and_left_open_and_body_comes_from_a_keyword(sitl):
    endpoint, session = sitl
    subscriber, received = subscribe(session, "lab/sitl/drone2/motors")
    own = zenoh.open(peer_config(connect=[endpoint]))
    try:
        with open_driver("sim://?key_prefix=lab&max=700", body="drone2", session=own) as motors:
            motors.arm()
            until_routed(motors, received, [400.0] * 4)
            motors.write([750.0] * 4)
            key, (_, *omega), _ = next_sample(received)
            assert key == "lab/sitl/drone2/motors" and omega == [700.0] * 4
        assert not own.is_closed()
    finally:
        subscriber.undeclare()
        own.close()


def test_sim_without_a_body_name_is_refused():
    with pytest.raises(ValueError, match="rigid-body name"):
        open_driver("sim://", session=object())
