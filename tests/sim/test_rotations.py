"""Quaternion and Euler-angle maths (SPEC §2): q scalar first, body -> world, R = Rz Ry Rx."""

from __future__ import annotations

import numpy as np
import pytest

from sim import rotations

RNG_SEED = 20240611


def rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@pytest.fixture
def angles():
    """200 ZYX Euler triples (φ, θ, ψ) inside the canonical ranges, clear of gimbal lock."""
    rng = np.random.default_rng(RNG_SEED)
    roll = rng.uniform(-np.pi, np.pi, 200)
    pitch = rng.uniform(-1.5, 1.5, 200)
    yaw = rng.uniform(-np.pi, np.pi, 200)
    return roll, pitch, yaw


@pytest.fixture
def unit_quaternions():
    rng = np.random.default_rng(RNG_SEED + 1)
    return rotations.normalize(rng.normal(size=(200, 4)))


def test_from_euler_then_to_euler_returns_the_same_angles(angles):
    q = rotations.from_euler(*angles)
    np.testing.assert_allclose(rotations.to_euler(q), np.stack(angles, axis=-1), atol=1e-12)


def test_from_euler_gives_unit_quaternions(angles):
    q = rotations.from_euler(*angles)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)


def test_to_euler_then_from_euler_returns_the_same_rotation(unit_quaternions):
    q = unit_quaternions
    back = rotations.from_euler(*np.moveaxis(rotations.to_euler(q), -1, 0))
    # q and -q are the same rotation: compare up to the sign.
    sign = np.sign(np.sum(back * q, axis=-1, keepdims=True))
    np.testing.assert_allclose(back * sign, q, atol=1e-9)


def test_to_euler_stays_in_the_canonical_ranges(unit_quaternions):
    roll, pitch, yaw = np.moveaxis(rotations.to_euler(unit_quaternions), -1, 0)
    assert np.all((roll > -np.pi) & (roll <= np.pi))
    assert np.all((pitch >= -np.pi / 2) & (pitch <= np.pi / 2))
    assert np.all((yaw > -np.pi) & (yaw <= np.pi))


def test_rotation_matrix_is_orthonormal_with_determinant_one(unit_quaternions):
    rot = rotations.rotation_matrix(unit_quaternions)
    eye = np.broadcast_to(np.eye(3), rot.shape)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), eye, atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-14)


def test_rotation_matrix_equals_rz_ry_rx_built_by_hand(angles):
    q = rotations.from_euler(*angles)
    rot = rotations.rotation_matrix(q)
    for i, (phi, theta, psi) in enumerate(zip(*angles)):
        np.testing.assert_allclose(rot[i], rz(psi) @ ry(theta) @ rx(phi), atol=1e-14)


def test_rotation_matrix_maps_body_axes_into_ned_as_named():
    # Yaw +90°: the nose (body x) points east (world y).
    east = rotations.rotation_matrix(rotations.from_euler(0.0, 0.0, np.pi / 2)) @ [1, 0, 0]
    np.testing.assert_allclose(east, [0, 1, 0], atol=1e-15)
    # Pitch +30°: the nose rises, i.e. points to negative world z (NED: up is -z).
    nose = rotations.rotation_matrix(rotations.from_euler(0.0, np.radians(30), 0.0)) @ [1, 0, 0]
    np.testing.assert_allclose(nose, [np.cos(np.radians(30)), 0, -np.sin(np.radians(30))],
                               atol=1e-15)
    # Roll +30°: the right arm (body y) dips, i.e. points to positive world z.
    right = rotations.rotation_matrix(rotations.from_euler(np.radians(30), 0.0, 0.0)) @ [0, 1, 0]
    np.testing.assert_allclose(right, [0, np.cos(np.radians(30)), np.sin(np.radians(30))],
                               atol=1e-15)


def test_rotation_matrix_of_a_batch_has_the_batch_shape(unit_quaternions):
    q = unit_quaternions.reshape(10, 20, 4)
    rot = rotations.rotation_matrix(q)
    assert rot.shape == (10, 20, 3, 3)
    np.testing.assert_array_equal(rot[3, 7], rotations.rotation_matrix(q[3, 7]))


def test_multiply_composes_rotations_like_matrix_products(unit_quaternions):
    a, b = unit_quaternions[:100], unit_quaternions[100:]
    np.testing.assert_allclose(rotations.rotation_matrix(rotations.multiply(a, b)),
                               rotations.rotation_matrix(a) @ rotations.rotation_matrix(b),
                               atol=1e-14)


def test_multiply_has_the_identity_as_neutral_element_and_is_associative(unit_quaternions):
    a, b, c = unit_quaternions[:50], unit_quaternions[50:100], unit_quaternions[100:150]
    one = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(rotations.multiply(one, a), a, atol=0)
    np.testing.assert_allclose(rotations.multiply(a, one), a, atol=0)
    np.testing.assert_allclose(rotations.multiply(rotations.multiply(a, b), c),
                               rotations.multiply(a, rotations.multiply(b, c)), atol=1e-15)


def test_multiply_by_the_conjugate_gives_the_identity(unit_quaternions):
    q = unit_quaternions
    identity = np.broadcast_to([1.0, 0.0, 0.0, 0.0], q.shape)
    np.testing.assert_allclose(rotations.multiply(q, rotations.conjugate(q)), identity, atol=1e-15)
    np.testing.assert_allclose(rotations.multiply(rotations.conjugate(q), q), identity, atol=1e-15)


def test_conjugate_of_a_product_is_the_reversed_product_of_conjugates(unit_quaternions):
    a, b = unit_quaternions[:100], unit_quaternions[100:]
    conj = rotations.conjugate
    np.testing.assert_allclose(conj(rotations.multiply(a, b)),
                               rotations.multiply(conj(b), conj(a)), atol=1e-15)


def test_conjugate_is_the_inverse_rotation(unit_quaternions):
    rot = rotations.rotation_matrix(unit_quaternions)
    np.testing.assert_allclose(rotations.rotation_matrix(rotations.conjugate(unit_quaternions)),
                               np.swapaxes(rot, -1, -2), atol=1e-15)


def test_normalize_gives_unit_norm_and_keeps_the_direction():
    q = np.array([[2.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_allclose(rotations.normalize(q), [[1, 0, 0, 0], [0.5, 0.5, 0.5, 0.5]])


def test_yaw_only_keeps_the_heading_and_levels_the_attitude(angles):
    q = rotations.from_euler(*angles)
    level = rotations.to_euler(rotations.yaw_only(q))
    np.testing.assert_allclose(level[:, :2], 0.0, atol=1e-15)
    np.testing.assert_allclose(level[:, 2], rotations.to_euler(q)[:, 2], atol=1e-12)


def test_body_rates_inverts_the_quaternion_kinematics(unit_quaternions):
    rng = np.random.default_rng(RNG_SEED + 2)
    omega = rng.normal(size=(200, 3))
    q = unit_quaternions
    q_dot = 0.5 * rotations.multiply(q, np.concatenate([np.zeros((200, 1)), omega], axis=-1))
    np.testing.assert_allclose(rotations.body_rates(q, q_dot), omega, atol=1e-14)
