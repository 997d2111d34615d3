"""SPEC §9's wire formats: Zenoh keys, binary messages and command words, pack and unpack.

Standard library only, so the runtime, the drivers, the SITL simulator, the mocap bridge and
ground-station tools share one definition of every byte:

- `mocap/<body>/pose`: POSE, `'<QI7d'` — source timestamp [ns, sender's clock], frame
  number, x y z [m, NED], qw qx qy qz (68 bytes);
- `quad/<body>/setpoint`: SETPOINT, `'<Q3d'` — timestamp [ns], x y z [m, NED] (32 bytes);
- `quad/<body>/command`: UTF-8 text, one of the `Command` words;
- `sitl/<body>/motors`: MOTORS, `'<Q4d'` — timestamp [ns], Ω1…Ω4 [rad/s] (40 bytes);
- `sitl/<body>/clock` (SITL lockstep, beside SPEC §9): SITL_CLOCK, `'<QqI'` — see below.

Keys are `<prefix>/<kind>/<body>/<leaf>`; `spec_key` refuses body names and prefixes that
would change that shape.
"""

from __future__ import annotations

import enum
import math
import re
import struct
from collections.abc import Iterable

POSE = struct.Struct("<QI7d")
"""`mocap/<body>/pose`: t_source_ns, frame, x, y, z, qw, qx, qy, qz."""
POSE_FRAME_OFFSET = 8
"""Where the frame number starts in a POSE message."""
SETPOINT = struct.Struct("<Q3d")
"""`quad/<body>/setpoint`: t_ns, x, y, z [m, NED]."""
MOTORS = struct.Struct("<Q4d")
"""`sitl/<body>/motors`: t_ns, Ω1…Ω4 [rad/s] in SPEC §2 motor order; all zeros when disarmed."""
SITL_CLOCK = struct.Struct("<QqI")
"""`sitl/<body>/clock`, SITL lockstep only: the simulated time of a frame [ns], the frame
number of the newest pose published just before it (-1: none in this frame), and how many
setpoints and commands the simulator has published so far. Zenoh keeps each key's messages
in order but not the order between keys, so the runtime waits for that pose and those
messages before it computes the frame's command."""
MAX_COMMAND_BYTES = 64
"""A longer command payload is rejected unread."""


class Command(enum.Enum):
    """The ground station's commands (`quad/<body>/command` words, MAVLink COMMAND_LONG)."""

    ARM = "arm"
    DISARM = "disarm"
    TERMINATE = "terminate"


COMMAND_WORDS: tuple[str, ...] = tuple(c.value for c in Command)

KEY_CHUNK = re.compile(r"[A-Za-z0-9_.\-]+")
"""One chunk of a key prefix: no wildcards, no '/'."""


def key_prefix_ok(prefix: str) -> bool:
    """'' or key chunks joined by single '/' (no wildcards, no leading, trailing or doubled '/')."""
    return not prefix or all(KEY_CHUNK.fullmatch(chunk) for chunk in prefix.split("/"))


def spec_key(kind: str, body: str, leaf: str, key_prefix: str = "") -> str:
    """`<prefix>/<kind>/<body>/<leaf>`, refusing body names and prefixes that would change the
    key's shape (a trailing '/' on the prefix is allowed)."""
    if not body or "/" in body or any(c in body for c in "*$?#"):
        raise ValueError(f"a rigid-body name without '/' or wildcards is needed, got {body!r}")
    key_prefix = key_prefix.removesuffix("/")
    if not key_prefix_ok(key_prefix):
        raise ValueError(f"key prefix {key_prefix!r}: must be '' or key chunks of letters, digits, '_', "
                         f"'-', '.' joined by single '/' (no wildcards)")
    return f"{key_prefix}/{kind}/{body}/{leaf}" if key_prefix else f"{kind}/{body}/{leaf}"


def pose_key(body: str, key_prefix: str = "") -> str:
    return spec_key("mocap", body, "pose", key_prefix)


def motors_key(body: str, key_prefix: str = "") -> str:
    return spec_key("sitl", body, "motors", key_prefix)


def sitl_clock_key(body: str, key_prefix: str = "") -> str:
    return spec_key("sitl", body, "clock", key_prefix)


def encode_pose(t_source_ns: int, frame: int, position, quaternion) -> bytes:
    """The 68-byte message; a timestamp or frame number outside its field raises ValueError."""
    if not 0 <= t_source_ns < 2**64:
        raise ValueError(f"t_source_ns = {t_source_ns} does not fit an unsigned 64-bit field")
    if not 0 <= frame < 2**32:
        raise ValueError(f"frame = {frame} does not fit an unsigned 32-bit field")
    x, y, z = (float(v) for v in position)
    qw, qx, qy, qz = (float(v) for v in quaternion)
    return POSE.pack(int(t_source_ns), int(frame), x, y, z, qw, qx, qy, qz)


_FRAME = struct.Struct("<I")


def pose_frame(payload) -> int:
    """The frame number of a POSE payload; -1 if it is too short to hold one."""
    if len(payload) < POSE_FRAME_OFFSET + _FRAME.size:
        return -1
    return _FRAME.unpack_from(payload, POSE_FRAME_OFFSET)[0]


def encode_command(command: Command) -> bytes:
    """The `quad/<body>/command` payload of `command`."""
    return command.value.encode("utf-8")


def parse_command(payload: bytes | None) -> Command | None:
    """The Command a UTF-8 payload names (surrounding whitespace ignored); None for anything else."""
    if payload is None or len(payload) > MAX_COMMAND_BYTES:
        return None
    try:
        text = payload.decode("utf-8").strip()
    except UnicodeDecodeError:
        return None
    try:
        return Command(text)
    except ValueError:
        return None


def encode_setpoint(stamp_ns: int, position_ned: Iterable[float]) -> bytes:
    """The SETPOINT wire form."""
    x, y, z = position_ned
    return SETPOINT.pack(stamp_ns, x, y, z)


def decode_setpoint(payload: bytes | None) -> tuple[int, tuple[float, float, float]] | None:
    """(stamp_ns, (x, y, z)) of a SETPOINT with finite coordinates; None for anything else."""
    if payload is None or len(payload) != SETPOINT.size:
        return None
    stamp, x, y, z = SETPOINT.unpack(payload)
    if not all(math.isfinite(v) for v in (x, y, z)):
        return None
    return stamp, (x, y, z)


def decode_motors(payload) -> tuple[int, tuple[float, ...]] | None:
    """(stamp_ns, (Ω1…Ω4)) of a MOTORS message; None if its size is wrong."""
    if len(payload) != MOTORS.size:
        return None
    stamp, *omega = MOTORS.unpack(payload)
    return stamp, tuple(omega)
