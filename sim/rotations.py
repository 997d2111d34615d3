"""Quaternion and Euler-angle maths (SPEC §2), pure and batched over a leading axis.

q = (qw, qx, qy, qz), scalar first, rotating body vectors into the world frame;
Euler angles are ZYX (yaw ψ, pitch θ, roll φ) with R = Rz(ψ) Ry(θ) Rx(φ).
numpy only: the onboard runtime may import this module.
"""

from __future__ import annotations

import numpy as np


def rotation_entries(w, x, y, z):
    """The nine entries R00, R01, …, R22 of R(q), for floats or arrays alike.

    Homogeneous in q, hence exact only for a unit quaternion.
    """
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    wx, wy, wz, xy, xz, yz = w * x, w * y, w * z, x * y, x * z, y * z
    return (ww + xx - yy - zz, 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), ww - xx + yy - zz, 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), ww - xx - yy + zz)


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """R(q) [..., 3, 3] with v_world = R v_body."""
    entries = rotation_entries(*np.moveaxis(np.asarray(q, dtype=float), -1, 0))
    return np.stack(entries, axis=-1).reshape(*np.shape(q)[:-1], 3, 3)


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def conjugate(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def to_euler(q: np.ndarray) -> np.ndarray:
    """(φ, θ, ψ) [..., 3]: φ, ψ in (−π, π], θ in [−π/2, π/2]."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), w * w - x * x - y * y + z * z)
    pitch = np.arcsin(np.clip(2 * (w * y - x * z), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), w * w + x * x - y * y - z * z)
    return np.stack([roll, pitch, yaw], axis=-1)


def from_euler(roll, pitch, yaw) -> np.ndarray:
    """Quaternion [..., 4] of ZYX Euler angles."""
    cr, sr = np.cos(np.multiply(roll, 0.5)), np.sin(np.multiply(roll, 0.5))
    cp, sp = np.cos(np.multiply(pitch, 0.5)), np.sin(np.multiply(pitch, 0.5))
    cy, sy = np.cos(np.multiply(yaw, 0.5)), np.sin(np.multiply(yaw, 0.5))
    return np.stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ], axis=-1)


def tilt(q: np.ndarray) -> np.ndarray:
    """The angle between the body's z axis and the vertical [rad] [...] of unit quaternions
    [..., 4]: acos(R₃₃), R₃₃ = 1 − 2(qx² + qy²); beyond π/2 the vehicle is upside down."""
    q = np.asarray(q, dtype=float)
    return np.arccos(np.clip(1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2), -1.0, 1.0))


def yaw_only(q: np.ndarray) -> np.ndarray:
    """The level attitude with the same heading as q."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    yaw = np.arctan2(2 * (w * z + x * y), w * w + x * x - y * y - z * z)
    zeros = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), zeros, zeros, np.sin(yaw / 2)], axis=-1)


def body_rates(q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """Body rates ω from q and its time derivative: (0, ω) = 2 q* ⊗ q̇."""
    return 2.0 * multiply(conjugate(q), q_dot)[..., 1:]
