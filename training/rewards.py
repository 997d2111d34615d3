"""The reward of SPEC §6 (thesis eq. 6.3 and 6.5): a pure, batched function and its three
parameter sets.

    r = max(0, Σ_k tanh(1 − p1_k Δpos_k² − p2_k Δang_k²)
               − p3 · mean_i(Δa_i²) − p4 · mean_i((a_i − a_base)²))

k runs over (x, φ), (y, θ), (z, ψ); Δpos = target − position [m], Δang = (φ, θ, ψ) [rad]
(the target attitude is level); Δa = a_t − a_{t−1} and a − a_base in normalised action
units, averaged over the four motors.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from policy.observation import command_to_action
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class RewardParams:
    """The four weights of one reward (SPEC §6 table)."""

    p1: tuple[float, float, float]
    """Position error weights, x y z [1/m²]."""
    p2: tuple[float, float, float]
    """Attitude weights, φ θ ψ [1/rad²]."""
    p3: float
    """Action-change penalty, per normalised unit²."""
    p4: float
    """Penalty on the distance from a_base, per normalised unit²."""


class Reward(enum.Enum):
    """The reward parameter sets of SPEC §6, by name."""

    HOVER = "hover"
    TYPE1 = "type1"
    TYPE2 = "type2"

    @property
    def params(self) -> RewardParams:
        return PARAMS[self]


PARAMS: dict[Reward, RewardParams] = {
    Reward.HOVER: RewardParams(p1=(0.0, 0.0, 0.0), p2=(20.0, 20.0, 10.0), p3=0.8, p4=0.03),
    Reward.TYPE1: RewardParams(p1=(3.0, 3.0, 3.0), p2=(20.0, 20.0, 10.0), p3=0.8, p4=0.0),
    Reward.TYPE2: RewardParams(p1=(10.0, 10.0, 20.0), p2=(0.0, 0.0, 0.0), p3=0.8, p4=0.0),
}


def base_command(vehicle: Vehicle) -> float:
    """Ω_base: the per-motor command of half the hover thrust, √(m g / 8 ct) for rad/s motors."""
    half_hover_per_motor = vehicle.mass_kg * vehicle.gravity_mps2 / 8.0
    return float(vehicle.actuator.command_for_thrust(np.array(half_hover_per_motor)))


def base_action(vehicle: Vehicle) -> float:
    """a_base: Ω_base as a normalised action."""
    act = vehicle.actuator
    return float(command_to_action(base_command(vehicle), act.min, act.max))


def reward(params: RewardParams, delta_pos: np.ndarray, euler: np.ndarray, action: np.ndarray,
           prev_action: np.ndarray, a_base: float) -> np.ndarray:
    """Per-vehicle reward [N] from Δpos [N, 3], (φ, θ, ψ) [N, 3], a_t and a_{t−1} [N, 4]."""
    p1, p2 = np.asarray(params.p1), np.asarray(params.p2)
    shaping = np.tanh(1.0 - p1 * np.square(delta_pos) - p2 * np.square(euler)).sum(axis=-1)
    smooth = params.p3 * np.mean(np.square(action - prev_action), axis=-1)
    effort = params.p4 * np.mean(np.square(action - a_base), axis=-1)
    return np.maximum(0.0, shaping - smooth - effort)
