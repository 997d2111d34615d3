"""SPEC §9's wire formats: sizes, round trips, the keys and the command words."""

import math
import struct

import pytest

from wire.messages import (
    MOTORS,
    POSE,
    SETPOINT,
    SITL_CLOCK,
    Command,
    decode_motors,
    decode_setpoint,
    encode_command,
    encode_pose,
    encode_setpoint,
    motors_key,
    parse_command,
    pose_frame,
    pose_key,
    sitl_clock_key,
    spec_key,
)


def test_the_messages_have_the_sizes_of_spec_section_9():
    assert (POSE.size, SETPOINT.size, MOTORS.size, SITL_CLOCK.size) == (68, 32, 40, 20)
    assert POSE.format == "<QI7d" and SETPOINT.format == "<Q3d" and MOTORS.format == "<Q4d"


def test_a_pose_round_trips_and_its_frame_is_read_without_decoding_it():
    payload = encode_pose(123, 4_000_000_000, (1.0, -2.0, -0.5), (1.0, 0.0, 0.0, 0.0))
    assert POSE.unpack(payload) == (123, 4_000_000_000, 1.0, -2.0, -0.5, 1.0, 0.0, 0.0, 0.0)
    assert pose_frame(payload) == 4_000_000_000 and pose_frame(payload[:11]) == -1
    with pytest.raises(ValueError, match="frame"):
        encode_pose(0, 2**32, (0, 0, 0), (1, 0, 0, 0))
    with pytest.raises(ValueError, match="t_source_ns"):
        encode_pose(-1, 0, (0, 0, 0), (1, 0, 0, 0))


def test_a_setpoint_round_trips_and_anything_else_is_refused():
    assert decode_setpoint(encode_setpoint(7, (0.5, -1.0, -1.5))) == (7, (0.5, -1.0, -1.5))
    bad = (None, b"", encode_setpoint(1, (0, 0, 0))[:-1], struct.pack("<Q3d", 1, math.nan, 0, 0),
           struct.pack("<Q3d", 1, 0, math.inf, 0))
    assert [decode_setpoint(p) for p in bad] == [None] * len(bad)


def test_a_motor_command_decodes_and_a_wrong_size_is_refused():
    assert decode_motors(MOTORS.pack(5, 100.0, 200.0, 300.0, 400.0)) == (5, (100.0, 200.0, 300.0, 400.0))
    assert decode_motors(b"\0" * 39) is None


def test_every_key_has_the_spec_shape():
    assert pose_key("cf1") == "mocap/cf1/pose"
    assert motors_key("cf1", "lab") == "lab/sitl/cf1/motors"
    assert sitl_clock_key("cf1", "lab/") == "lab/sitl/cf1/clock"


def test_keys_follow_spec_section_9_with_the_prefix():
    assert spec_key("mocap", "drone1", "pose") == "mocap/drone1/pose"
    assert spec_key("quad", "d", "status", "lab") == "lab/quad/d/status"
    with pytest.raises(ValueError, match="rigid-body name"):
        spec_key("quad", "a/*", "status")
    assert spec_key("quad", "d", "status", "lab/") == "lab/quad/d/status"     # one trailing '/' is fine
    for prefix in ("/lab", "a//b", "lab/*", "lab//"):
        with pytest.raises(ValueError, match="key prefix"):
            spec_key("quad", "d", "status", prefix)


def test_parse_command_accepts_exactly_the_three_words():
    assert [parse_command(p) for p in (b"arm", b"disarm\n", b"terminate")] == [Command.ARM, Command.DISARM,
                                                                                   Command.TERMINATE]
    assert [parse_command(p) for p in (None, b"Arm", b"\xc3", b"x" * 65)] == [None] * 4


def test_every_command_round_trips_through_its_payload():
    assert [parse_command(encode_command(c)) for c in Command] == list(Command)
    assert encode_command(Command.ARM) == b"arm"
