"""Pose messages that are not the vehicle's: garbage bytes and spoofed poses, for SITL's faults.

Each forger is a pure function of a random generator and what the real frame would have
carried (its source time, frame number and the vehicle's pose) and returns the bytes that go
out on `mocap/<body>/pose` in its place. A forged message that has a pose's size carries the
real frame's number: in lockstep the runtime waits for the frame number announced with each
tick (`sitl.simulator`), so a spoof in the slot is the one announced, whatever the thread
timing; a message the runtime's link refuses outright (`firmware_py.pose.content_reason`:
garbage of any size) never takes the slot and is announced as no frame. What the runtime
must do with them: reject and count them (the link's content checks, the validator's, the
estimator's innovation gates) and fly on as through a lost frame.

- garbage: random bytes of any length but a pose's, or a pose's length whose seven numbers
  are random bits (NaN, infinite, beyond the arena, a quaternion far from unit length);
- spoof: a well-formed pose that lies: displaced 0.3–2 m in a random direction, turned
  20–90° about a random axis, stamped 0.6–5 s in the past (a replayed recording) or
  0.2–5 s in the future. Each spoofed frame lies its own way, so spoofed frames never agree
  with each other as a relocated body's would.
"""

from __future__ import annotations

import math

import numpy as np

from sim import rotations
from wire.messages import POSE

SPOOF_OFFSET_M = (0.3, 2.0)
"""How far a displaced spoof puts the body [m]."""
SPOOF_TURN_RAD = (math.radians(20.0), math.radians(90.0))
"""How far a turned spoof rotates the body [rad]."""
SPOOF_STALE_S = (0.6, 5.0)
"""How old a replayed spoof's time stamp is [s] (older than the validator's 0.5 s limit)."""
SPOOF_FUTURE_S = (0.2, 5.0)
"""How far ahead a spoof's time stamp runs [s]."""
_NUMBERS_BYTES = POSE.size - 12
"""The seven doubles after the time stamp (8 bytes) and the frame number (4)."""


def _unit_vector(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / max(float(np.linalg.norm(v)), 1e-12)


def garbage(rng: np.random.Generator, stamp_ns: int, frame: int,
            position: np.ndarray, quaternion: np.ndarray) -> bytes:
    """Bytes that are not a pose (the pose arguments are ignored: garbage knows nothing)."""
    if rng.random() < 0.5:
        size = int(rng.integers(0, 2 * POSE.size))
        size += size >= POSE.size                     # any length but a pose's
        return rng.bytes(size)
    return POSE.pack(stamp_ns, frame & 0xFFFFFFFF, *np.zeros(7))[:12] + rng.bytes(_NUMBERS_BYTES)


def spoof(rng: np.random.Generator, stamp_ns: int, frame: int,
          position: np.ndarray, quaternion: np.ndarray) -> bytes:
    """A well-formed pose that is wrong in one way, drawn at random (see the module's list)."""
    position = np.asarray(position, dtype=float).copy()
    quaternion = np.asarray(quaternion, dtype=float).copy()
    way = int(rng.integers(4))
    if way == 0:
        position += _unit_vector(rng) * rng.uniform(*SPOOF_OFFSET_M)
    elif way == 1:
        half = rng.uniform(*SPOOF_TURN_RAD) / 2
        turn = np.concatenate([[math.cos(half)], math.sin(half) * _unit_vector(rng)])
        quaternion = rotations.normalize(rotations.multiply(quaternion[None], turn[None]))[0]
    elif way == 2:
        stamp_ns = max(0, stamp_ns - int(rng.uniform(*SPOOF_STALE_S) * 1e9))
    else:
        stamp_ns += int(rng.uniform(*SPOOF_FUTURE_S) * 1e9)
    return POSE.pack(stamp_ns, frame & 0xFFFFFFFF, *position, *quaternion)


FORGERS = {"garbage": garbage, "spoof": spoof}
"""Fault kind → the forger of the messages it sends in place of real frames."""
