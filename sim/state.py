"""The simulator's state vector: one layout, named slices, no magic indices.

state[..., POS]   x, y, z       world NED [m]
state[..., VEL]   u, v, w       body FRD velocity [m/s]
state[..., QUAT]  qw..qz        body → NED, scalar first
state[..., RATE]  p, q, r       body rates [rad/s]
state[..., MOTOR] actual motor command, only with the `motor_lag` effect [actuator unit]
state[..., model.history]  the commands of the last ticks, newest first, only with the
                  `motor_delay` effect (`sim.dynamics.Model.history`, `full_state`)
"""

from __future__ import annotations

import numpy as np

from sim import rotations

POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATE = slice(10, 13)
MOTOR = slice(13, 17)
RIGID_DIM = 13
LAGGED_DIM = 17
NAMES = ("x", "y", "z", "u", "v", "w", "qw", "qx", "qy", "qz", "p", "q", "r", "o1", "o2", "o3", "o4")


def initial_state(n: int = 1, position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                  velocity=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), motor=None) -> np.ndarray:
    """A batch of n identical states; `motor` (one value or four) adds the motor-lag states."""
    dim = RIGID_DIM if motor is None else LAGGED_DIM
    state = np.zeros((n, dim))
    state[:, POS] = position
    state[:, VEL] = velocity
    state[:, QUAT] = rotations.from_euler(*euler)
    state[:, RATE] = rates
    if motor is not None:
        state[:, MOTOR] = motor
    return state


def world_velocity(state: np.ndarray) -> np.ndarray:
    """ṗ = R(q) v_b [..., 3]."""
    rot = rotations.rotation_matrix(state[..., QUAT])
    return np.einsum("...ij,...j->...i", rot, state[..., VEL])
