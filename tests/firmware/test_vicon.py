"""Vicon Tracker's UDP object stream: the packet layout, hostile packets, and the conversion of
z-up/FLU poses to NED/FRD (firmware_py.vicon)."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest

from firmware_py.vicon import (
    FrameConversion,
    ViconObject,
    ViconPacketError,
    axis_map,
    encode_vicon_packet,
    euler_xyz_matrix,
    parse_vicon_packet,
)

DEG = math.pi / 180


def packet_by_hand(frame, items):
    """Built field by field from the documented layout, independently of encode_vicon_packet."""
    out = frame.to_bytes(4, "little") + bytes([len(items)])
    for item_id, data in items:
        out += bytes([item_id]) + len(data).to_bytes(2, "little") + data
    return out


def object_data(name: bytes, t, r):
    return name.ljust(24, b"\0") + b"".join(struct.pack("<d", v) for v in (*t, *r))


def rotation_of(q):
    """R(q) for q = (qw, qx, qy, qz), body -> world (SPEC §2)."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def ned(t_mm=(0.0, 0.0, 0.0), r_rad=(0.0, 0.0, 0.0), conversion=None):
    return (conversion or FrameConversion()).pose_ned(ViconObject(7, "drone1", t_mm, r_rad))


def test_a_hand_built_packet_with_two_objects_parses_field_by_field():
    data = packet_by_hand(123456, [(0, object_data(b"drone1", (1000.5, -20.0, 300.0), (0.1, -0.2, 3.0))),
                                   (0, object_data(b"wand", (1.0, 2.0, 3.0), (0.0, 0.0, 0.5)))])
    assert len(data) == 5 + 2 * 75
    drone, wand = parse_vicon_packet(data)
    assert drone == ViconObject(123456, "drone1", (1000.5, -20.0, 300.0), (0.1, -0.2, 3.0))
    assert (wand.name, wand.rotation_rad[2]) == ("wand", 0.5)
    assert encode_vicon_packet(123456, [("drone1", (1000.5, -20.0, 300.0), (0.1, -0.2, 3.0)),
                                        ("wand", (1.0, 2.0, 3.0), (0.0, 0.0, 0.5))]) == data


def test_unknown_items_are_skipped_by_their_size_and_longer_objects_read_their_first_72_bytes():
    longer = object_data(b"a" * 24, (1, 2, 3), (0, 0, 0)) + b"extra"
    data = packet_by_hand(1, [(5, b"\x01\x02\x03"), (0, longer)])
    (obj,) = parse_vicon_packet(data)
    assert obj.name == "a" * 24 and obj.translation_mm == (1.0, 2.0, 3.0)


ONE = packet_by_hand(9, [(0, object_data(b"x", (1, 0, 0), (0, 0, 0)))])


@pytest.mark.parametrize("data, where", [
    (b"\x01\x00\x00", "shorter than the 5-byte header"),
    (ONE[:-1], "claims 72 bytes, 71 are left"),
    (ONE[:5] + b"\x00", "item 1 of 1 is missing"),
    (b"\x09\x00\x00\x00\x03" + ONE[5:], "item 2 of 3 is missing"),
    (packet_by_hand(9, [(0, b"\0" * 40)]), "object item 1 has 40 bytes"),
    (b"\0" * 70_000, "longer than any UDP datagram"),
])
def test_truncated_and_inconsistent_packets_are_rejected_saying_where(data, where):
    with pytest.raises(ViconPacketError, match=where):
        parse_vicon_packet(data)


def test_random_bytes_never_raise_anything_but_a_packet_error():
    rng = random.Random(4)
    good = packet_by_hand(3, [(0, object_data(b"drone1", (1, 2, 3), (0.1, 0.2, 0.3)))] * 3)
    for trial in range(3000):
        if trial % 2:
            data = bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 300)))
        else:                                                  # a good packet with bytes flipped or cut
            data = bytearray(good[:rng.randrange(len(good) + 1)])
            for _ in range(rng.randrange(4)):
                if data:
                    data[rng.randrange(len(data))] = rng.getrandbits(8)
        try:
            for obj in parse_vicon_packet(bytes(data)):
                assert isinstance(obj.name, str) and len(obj.translation_mm) == 3
        except ViconPacketError:
            pass


def test_a_name_that_is_not_utf8_is_replaced_not_raised_and_all_zero_objects_are_occluded():
    (obj,) = parse_vicon_packet(packet_by_hand(1, [(0, object_data(b"\xff\xfedrone", (0, 0, 0), (0, 0, 0)))]))
    assert obj.name.endswith("drone") and obj.name != "drone" and obj.occluded
    assert not ViconObject(1, "d", (0.0, 0.0, 0.0), (0.0, 0.0, 1e-9)).occluded


def test_position_in_mm_z_up_becomes_metres_ned_and_level_is_the_identity():
    position, quaternion = ned((1000.0, 2000.0, 500.0))
    assert position == pytest.approx((1.0, -2.0, -0.5))
    assert quaternion == pytest.approx((1.0, 0.0, 0.0, 0.0))


def test_a_left_turn_seen_from_above_is_a_negative_ned_yaw():
    _, q = ned(r_rad=(0.0, 0.0, 90 * DEG))                     # nose from mocap +x to +y (west)
    assert q == pytest.approx((math.cos(45 * DEG), 0.0, 0.0, -math.sin(45 * DEG)))
    assert rotation_of(q) @ [1, 0, 0] == pytest.approx([0.0, -1.0, 0.0])


def test_left_wing_up_is_a_positive_roll_and_nose_down_a_negative_pitch():
    _, roll = ned(r_rad=(30 * DEG, 0.0, 0.0))
    assert roll == pytest.approx((math.cos(15 * DEG), math.sin(15 * DEG), 0.0, 0.0))
    _, pitch = ned(r_rad=(0.0, 20 * DEG, 0.0))
    assert pitch == pytest.approx((math.cos(10 * DEG), 0.0, -math.sin(10 * DEG), 0.0))
    assert (rotation_of(pitch) @ [1, 0, 0])[2] > 0              # the nose points down (+z NED)


@pytest.mark.parametrize("order", ["intrinsic", "extrinsic"])
def test_combined_angles_compose_in_the_configured_order(order):
    angles = (30 * DEG, -25 * DEG, 100 * DEG)
    c = [math.cos(a) for a in angles]
    s = [math.sin(a) for a in angles]
    rx = np.array([[1, 0, 0], [0, c[0], -s[0]], [0, s[0], c[0]]])
    ry = np.array([[c[1], 0, s[1]], [0, 1, 0], [-s[1], 0, c[1]]])
    rz = np.array([[c[2], -s[2], 0], [s[2], c[2], 0], [0, 0, 1]])
    mocap = rx @ ry @ rz if order == "intrinsic" else rz @ ry @ rx
    flip = np.diag([1.0, -1.0, -1.0])
    _, q = ned(r_rad=angles, conversion=FrameConversion(euler=order))
    np.testing.assert_allclose(rotation_of(q), flip @ mocap @ flip, atol=1e-12)
    assert q[0] >= 0 and math.isclose(sum(v * v for v in q), 1.0)


def test_an_enu_arena_maps_east_to_ned_y_and_adds_the_origin():
    enu = FrameConversion(world_axes=("y", "x", "-z"), origin_ned_m=(0.5, 0.0, 0.0))
    position, q = ned((1000.0, 0.0, 250.0), conversion=enu)   # 1 m east, 0.25 m up
    assert position == pytest.approx((0.5, 1.0, -0.25))
    assert q == pytest.approx((math.cos(45 * DEG), 0.0, 0.0, math.sin(45 * DEG)))   # facing east


def test_non_finite_values_are_refused_naming_the_object():
    with pytest.raises(ValueError, match="'drone1' frame 7"):
        ned((math.nan, 0.0, 0.0))


def test_axis_maps_must_be_signed_permutations_and_must_not_mirror_one_frame_only():
    assert axis_map("x,-y,-z", "w").tolist() == [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    for bad in ("x,x,z", "x,y", "x,-w,z", ("x", "y", "zz")):
        with pytest.raises(ValueError, match="three distinct signed axes"):
            axis_map(bad, "world_axes")
    with pytest.raises(ValueError, match="mirrors"):
        FrameConversion(world_axes=("x", "y", "-z"))
    with pytest.raises(ValueError, match="'zyx'"):
        euler_xyz_matrix((0, 0, 0), "zyx")
    with pytest.raises(ValueError, match="'zyx'"):
        FrameConversion(euler="zyx")
