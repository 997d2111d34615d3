"""Vicon Tracker's "UDP object stream", converted to SPEC §9 poses in NED.

The packet (Vicon Tracker User Guide, "UDP Object Stream" output; the same layout is read by
independent clients, e.g. github.com/TheWorkshopByGM/Vicon_UDP_Stream), little-endian:

  uint32 frame number, uint8 items in block, then per item:
  uint8 item id (0 = object), uint16 item data size (72 for an object), then the item data:
  char[24] object name (NUL-padded), double[3] translation x y z [mm],
  double[3] rotation x y z [rad], Euler XYZ.

Tracker's Euler XYZ is taken as rotations about x, then the new y, then the newest z
(intrinsic, R = Rx·Ry·Rz, the reading used by the clients above); `euler="extrinsic"`
(R = Rz·Ry·Rx) is there for a system that turns out to differ — tilt the object by hand once
and check. Items with another id are skipped by their size; an object whose six values are
all exactly zero is what Tracker sends for an object it does not see, and is reported as
occluded rather than published at the origin.

Frames: the motion-capture world is z-up and its bodies FLU; SPEC §2 wants NED and FRD. The
conversion is two signed axis maps, `world_axes` (NED's x, y, z as mocap world axes,
default x→x, y→−y, z→−z) and `body_axes` (FRD's axes as the object's, default the same):
p_ned = W·p/1000 + origin_ned, R_ned = W·R·Bᵀ, q from R_ned (scalar first, body → NED).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from wire.messages import encode_pose, pose_key

PACKET_HEADER = struct.Struct("<IB")          # frame number, items in block
ITEM_HEADER = struct.Struct("<BH")            # item id, item data size
OBJECT_DATA = struct.Struct("<24s6d")         # name, translation [mm], rotation [rad]
OBJECT_ITEM_ID = 0
DEFAULT_PORT = 51001
MAX_PACKET_BYTES = 65507                      # the largest UDP payload


class ViconPacketError(ValueError):
    """A packet that is not a well-formed UDP object stream packet; the message says where."""


@dataclass(frozen=True)
class ViconObject:
    """One object of one packet, as Tracker sent it."""

    frame: int
    name: str
    translation_mm: tuple[float, float, float]
    rotation_rad: tuple[float, float, float]
    """Euler XYZ [rad]."""

    @property
    def occluded(self) -> bool:
        return not any(self.translation_mm) and not any(self.rotation_rad)


def parse_vicon_packet(data: bytes) -> list[ViconObject]:
    """The objects of one packet; ViconPacketError for a truncated or inconsistent one."""
    if len(data) < PACKET_HEADER.size:
        raise ViconPacketError(f"{len(data)} bytes, shorter than the {PACKET_HEADER.size}-byte header")
    if len(data) > MAX_PACKET_BYTES:
        raise ViconPacketError(f"{len(data)} bytes, longer than any UDP datagram")
    frame, items = PACKET_HEADER.unpack_from(data, 0)
    offset, objects = PACKET_HEADER.size, []
    for index in range(items):
        if offset + ITEM_HEADER.size > len(data):
            raise ViconPacketError(f"frame {frame}: item {index + 1} of {items} is missing "
                                   f"(packet ends at byte {len(data)})")
        item_id, size = ITEM_HEADER.unpack_from(data, offset)
        offset += ITEM_HEADER.size
        if offset + size > len(data):
            raise ViconPacketError(f"frame {frame}: item {index + 1} claims {size} bytes, "
                                   f"{len(data) - offset} are left")
        if item_id == OBJECT_ITEM_ID:
            if size < OBJECT_DATA.size:
                raise ViconPacketError(f"frame {frame}: object item {index + 1} has {size} bytes, "
                                       f"an object needs {OBJECT_DATA.size}")
            raw_name, tx, ty, tz, rx, ry, rz = OBJECT_DATA.unpack_from(data, offset)
            name = raw_name.split(b"\0", 1)[0].decode("utf-8", errors="replace")
            objects.append(ViconObject(frame, name, (tx, ty, tz), (rx, ry, rz)))
        offset += size
    return objects


def encode_vicon_packet(frame: int, objects: Sequence[tuple[str, Sequence[float], Sequence[float]]]) -> bytes:
    """A packet as Tracker sends it, from (name, translation [mm], rotation [rad]) per object."""
    if len(objects) > 255:
        raise ValueError(f"{len(objects)} objects: a packet holds at most 255")
    parts = [PACKET_HEADER.pack(frame, len(objects))]
    for name, translation, rotation in objects:
        raw = name.encode("utf-8")
        if len(raw) > 24:
            raise ValueError(f"object name {name!r} is longer than 24 bytes")
        parts.append(ITEM_HEADER.pack(OBJECT_ITEM_ID, OBJECT_DATA.size))
        parts.append(OBJECT_DATA.pack(raw, *translation, *rotation))
    return b"".join(parts)


def axis_map(spec: Sequence[str] | str, what: str) -> np.ndarray:
    """The signed permutation matrix M with target_axis_i = M[i] · source, from e.g. 'x,-y,-z'."""
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else [str(s).strip() for s in spec]
    matrix = np.zeros((3, 3))
    for row, name in enumerate(names if len(names) == 3 else []):
        sign, axis = (-1.0, name[1:]) if name.startswith("-") else (1.0, name.lstrip("+"))
        if axis not in ("x", "y", "z"):
            break
        matrix[row, "xyz".index(axis)] = sign
    used = np.abs(matrix)
    if not (np.all(used.sum(axis=0) == 1) and np.all(used.sum(axis=1) == 1)):
        raise ValueError(f"{what} {spec!r}: expected three distinct signed axes such as 'x,-y,-z'")
    return matrix


def euler_xyz_matrix(rotation_rad: Sequence[float], order: str = "intrinsic") -> np.ndarray:
    """R from Euler XYZ angles: intrinsic Rx·Ry·Rz, or extrinsic (about fixed axes) Rz·Ry·Rx."""
    a, b, c = rotation_rad
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    if order == "intrinsic":
        return rx @ ry @ rz
    if order == "extrinsic":
        return rz @ ry @ rx
    raise ValueError(f"euler order {order!r}: expected 'intrinsic' or 'extrinsic'")


def matrix_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (qw ≥ 0, scalar first) of a rotation matrix (Shepperd's method)."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    norm = math.sqrt(sum(v * v for v in q))
    sign = -1.0 if q[0] < 0 else 1.0
    return tuple(sign * v / norm for v in q)


@dataclass(frozen=True)
class FrameConversion:
    """From the motion-capture frames (z-up world, FLU bodies) to SPEC §2's NED and FRD."""

    world_axes: tuple[str, str, str] = ("x", "-y", "-z")
    """NED's x, y, z as signed mocap world axes (x→x, y→−y, z→−z: mocap x points north)."""
    body_axes: tuple[str, str, str] = ("x", "-y", "-z")
    """FRD's x, y, z as signed axes of the tracked object (FLU → FRD)."""
    origin_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Added after the axis map [m, NED]."""
    euler: str = "intrinsic"
    """How Tracker's Euler XYZ compose: 'intrinsic' (Rx·Ry·Rz) or 'extrinsic' (Rz·Ry·Rx)."""
    _w: np.ndarray = field(init=False, repr=False, compare=False)
    _b: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        w = axis_map(self.world_axes, "world_axes")
        b = axis_map(self.body_axes, "body_axes")
        if round(np.linalg.det(w) * np.linalg.det(b)) != 1:
            raise ValueError(f"world_axes {self.world_axes} and body_axes {self.body_axes}: one of them "
                             "mirrors the frame and the other does not, which no rotation can express")
        euler_xyz_matrix((0.0, 0.0, 0.0), self.euler)             # checks the order's name
        object.__setattr__(self, "_w", w)
        object.__setattr__(self, "_b", b)

    def pose_ned(self, obj: ViconObject) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(x, y, z [m, NED], (qw, qx, qy, qz) body → NED); ValueError for non-finite values."""
        values = obj.translation_mm + obj.rotation_rad
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"object {obj.name!r} frame {obj.frame}: non-finite values {values}")
        position = self._w @ (np.array(obj.translation_mm) / 1000.0) + np.array(self.origin_ned_m)
        rotation = self._w @ euler_xyz_matrix(obj.rotation_rad, self.euler) @ self._b.T
        return tuple(position.tolist()), matrix_quaternion(rotation)


@dataclass
class BridgeCounters:
    """What the bridge received and did with it."""

    packets: int = 0
    bad_packets: int = 0
    """Truncated, inconsistent or oversized packets (nothing of them published)."""
    published: int = 0
    unknown_objects: int = 0
    """Objects in the stream that no --object names (ignored)."""
    occluded: int = 0
    rejected: int = 0
    """Objects with non-finite values."""
    publish_errors: int = 0
    foreign_packets: int = 0
    """Packets from a sender other than the tracker (dropped unread)."""


class ViconBridge:
    """Republishes named Vicon objects as `<prefix>mocap/<body>/pose` (SPEC §9) on a Zenoh session.

    `objects` maps a Vicon object name to the rigid-body name used in the key. The source
    timestamp is the bridge's receive time (`clock_ns`, wall clock by default: Tracker's packets
    carry none); the runtime estimates the offset to its own clock. With `tracker` (an IP
    address) `serve` takes packets from that sender only and counts the rest in
    `foreign_packets`: a spoofed stream from another host publishes nothing.
    """

    def __init__(self, session, objects: dict[str, str], conversion: FrameConversion | None = None,
                 key_prefix: str = "", clock_ns=None, tracker: str | None = None):
        import zenoh

        if not objects:
            raise ValueError("the bridge needs at least one object to republish")
        self.tracker = None if tracker is None else tracker_address(tracker)
        self.conversion = conversion or FrameConversion()
        self.keys = {name: pose_key(body, key_prefix) for name, body in objects.items()}
        drop = zenoh.CongestionControl.DROP
        self._publishers = {name: session.declare_publisher(key, congestion_control=drop, express=True)
                            for name, key in self.keys.items()}
        self._encode = encode_pose
        self._clock_ns = clock_ns or time.time_ns
        self.counters = BridgeCounters()

    def handle(self, data: bytes, t_ns: int | None = None) -> int:
        """Publish the configured objects of one packet; the number published (never raises)."""
        t_ns = self._clock_ns() if t_ns is None else t_ns
        self.counters.packets += 1
        try:
            objects = parse_vicon_packet(data)
        except ViconPacketError:
            self.counters.bad_packets += 1
            return 0
        published = 0
        for obj in objects:
            publisher = self._publishers.get(obj.name)
            if publisher is None:
                self.counters.unknown_objects += 1
                continue
            if obj.occluded:
                self.counters.occluded += 1
                continue
            try:
                position, quaternion = self.conversion.pose_ned(obj)
                payload = self._encode(t_ns, obj.frame, position, quaternion)
            except ValueError:
                self.counters.rejected += 1
                continue
            try:
                publisher.put(payload)
            except Exception:                    # a closed session: counted, the loop goes on
                self.counters.publish_errors += 1
                continue
            published += 1
        self.counters.published += published
        return published

    def serve(self, sock, stop=None, duration_s: float | None = None) -> None:
        """Receive packets from a bound UDP socket until `stop` (a threading.Event) or the duration."""
        end = None if duration_s is None else time.monotonic() + duration_s
        sock.settimeout(0.1)
        while not (stop is not None and stop.is_set()) and (end is None or time.monotonic() < end):
            try:
                data, (host, _) = sock.recvfrom(MAX_PACKET_BYTES + 1)
            except TimeoutError:
                continue
            except OSError:                      # e.g. ICMP errors surfacing on the socket
                self.counters.bad_packets += 1
                continue
            if self.tracker is not None and host != self.tracker:
                self.counters.foreign_packets += 1
                continue
            self.handle(data)

    def close(self) -> None:
        publishers, self._publishers = self._publishers, {}
        for publisher in publishers.values():
            try:
                publisher.undeclare()
            except Exception:
                pass


def tracker_address(text: str) -> str:
    """The tracker's IPv4 address in the form a UDP socket reports senders; a ValueError naming
    `text` when it is none (a host name would be resolved once and could change)."""
    import ipaddress

    try:
        return str(ipaddress.IPv4Address(text.strip()))
    except ValueError:
        raise ValueError(f"--tracker {text!r}: expected the Vicon Tracker host's IPv4 address, "
                         "e.g. 192.168.1.5") from None
