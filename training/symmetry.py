"""The quadcopter's two mirror symmetries, used to make the actor exactly equivariant.

Reflecting the world and the body in the x–z plane (y → −y) maps a flight of the
SPEC §2 vehicle onto another valid flight: rotor 1 (front-right, counter-clockwise)
becomes rotor 3 (front-left, clockwise), 2 becomes 4, and roll, yaw and their rates change
sign (angular velocity is a pseudovector). Reflecting in the y–z plane (x → −x) swaps
rotors 1↔4 and 2↔3 and flips pitch and yaw. Gravity, the floor, the targets' and initial
states' distributions and the SPEC §6 rewards are unchanged by both.

An actor averaged over the group {identity, lateral, longitudinal, both},
π(s) = ¼ Σ_g P_g π_net(S_g s), obeys the symmetry exactly whatever its weights. The
practical gain: at a symmetric state (level, at rest, on target in the hover rig) its four
motor commands are equal by construction, so the policy cannot settle at a small tilt
— the steady attitude offset that an unconstrained network keeps because the reward is
nearly flat there. The maps act on named observations, so any layout works; a vehicle
with a centre-of-mass offset or a weak motor is not symmetric, and an actor trained with
this on should not be used for it.
"""

from __future__ import annotations

import numpy as np

FLIPPED: dict[str, frozenset[str]] = {
    "lateral": frozenset({"y", "v", "phi", "psi", "p", "r", "dy", "iy"}),
    "longitudinal": frozenset({"x", "u", "theta", "psi", "q", "r", "dx", "ix"}),
}
"""Observation names whose sign each mirror flips."""

MOTOR_SWAP: dict[str, tuple[int, int, int, int]] = {
    "lateral": (2, 3, 0, 1),        # 1↔3, 2↔4
    "longitudinal": (3, 2, 1, 0),   # 1↔4, 2↔3
}
"""Where each motor (0-based, SPEC §2 order) goes under each mirror."""

ACTION_NAMES = ("a1", "a2", "a3", "a4")
"""Observation names that hold an action (the `prev_action` group): permuted, not flipped."""


def mirror_matrices(names: tuple[str, ...] | list[str], mirror: str) -> tuple[np.ndarray, np.ndarray]:
    """(S [D, D], P [4, 4]) of one mirror: mirrored observation = S @ obs, action = P @ action."""
    swap = MOTOR_SWAP[mirror]
    motors = np.zeros((4, 4))
    motors[swap, np.arange(4)] = 1.0
    index = {name: i for i, name in enumerate(names)}
    obs = np.zeros((len(names), len(names)))
    for i, name in enumerate(names):
        if name in ACTION_NAMES:
            obs[index[ACTION_NAMES[swap[ACTION_NAMES.index(name)]]], i] = 1.0
        else:
            obs[i, i] = -1.0 if name in FLIPPED[mirror] else 1.0
    return obs, motors


def mirror_group(names: tuple[str, ...] | list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The four group elements: observation maps [4, D, D] and action maps [4, 4, 4].

    Every element is its own inverse, so P_g maps a mirrored action back as well."""
    names = tuple(names)
    s_lat, p_lat = mirror_matrices(names, "lateral")
    s_lon, p_lon = mirror_matrices(names, "longitudinal")
    eye_s, eye_p = np.eye(len(names)), np.eye(4)
    obs = np.stack([eye_s, s_lat, s_lon, s_lat @ s_lon])
    act = np.stack([eye_p, p_lat, p_lon, p_lat @ p_lon])
    return obs.astype(np.float32), act.astype(np.float32)
