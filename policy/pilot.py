"""A policy artifact as a controller of `sim.flight.fly`: the simulator's measured state and
the target in, rotor speeds out — the same observation builder and graph state as the
runtime, fed with the simulator's state instead of an estimate (ideal sensing)."""

from __future__ import annotations

import numpy as np

from policy.loader import Policy
from policy.observation import ObservationBuilder
from sim import rotations
from sim.state import POS, QUAT, RATE, VEL


class PolicyPilot:
    """One vehicle flown by a position policy (SPEC §8), at the policy's own control period."""

    def __init__(self, policy: Policy):
        if policy.metadata.task != "position":
            raise ValueError(f"{policy.path}: a {policy.metadata.task!r} policy; a flight along a "
                             f"trajectory needs a position policy")
        self.policy = policy
        self.builder = ObservationBuilder.from_metadata(policy.metadata)
        self.reset()

    def reset(self) -> None:
        self.builder.reset()
        self.state = self.policy.initial_state(1)
        self.action = np.zeros((1, 4), np.float32)
        self._first = True

    def update(self, state: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Rotor speeds [1, 4] for the state [1, ≥13] (SPEC §4) and the target [1, 3] NED."""
        position, target = state[:, POS], np.asarray(target, float)[:, :3]
        if not self._first:
            self.builder.advance(position, target)
        self._first = False
        obs = self.builder.observe(position, state[:, VEL], rotations.to_euler(state[:, QUAT]),
                                   state[:, RATE], target, prev_action=self.action)
        action, self.state = self.policy.step(obs, self.state)
        self.action = np.clip(action, -1.0, 1.0)
        return self.policy.rotor_speeds(action)
