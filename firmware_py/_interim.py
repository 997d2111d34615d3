"""INTERIM stand-ins for firmware_py.observer and firmware_py.supervisor (not yet landed);
deleted when they do. Minimal: arm/disarm/terminate, pose-loss cut."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from firmware_py.loop import Mode
from training.observation import observe


class ObservationBuilder:
    def __init__(self, layout, period):
        self.layout = layout

    def reset(self):
        pass

    def update(self, est, target, last_action):
        return observe(self.layout, est.position[None], est.velocity_body[None], est.euler[None],
                       est.rates[None], np.asarray(target)[None], prev_action=np.asarray(last_action)[None])


def check_policy_matches(metadata, vehicle, config):
    return None if metadata["vehicle_sha256"] == vehicle.sha256() else "vehicle_sha256"


@dataclass
class Transition:
    t: float
    from_mode: Mode
    to_mode: Mode
    reason: str


@dataclass
class Decision:
    mode: Mode
    run_policy: bool
    override: object = None
    transitions: list = field(default_factory=list)


class Supervisor:
    def __init__(self, config, vehicle, period, arm_refusal=None):
        self.config, self.refusal, self.mode = config, arm_refusal, Mode.DISARMED

    def arming_refusal(self, est):
        if self.refusal:
            return self.refusal
        return None if est.valid and est.age_s < 0.1 else "no fresh pose"

    def update(self, t, est, commands):
        transitions = []

        def go(mode, reason):
            transitions.append(Transition(t, self.mode, mode, reason))
            self.mode = mode
        for c in commands:
            if c == "terminate":
                go(Mode.TERMINATED, "terminate command")
            elif c == "disarm" and self.mode is not Mode.TERMINATED:
                go(Mode.DISARMED, "disarm command")
            elif c == "arm" and self.mode is Mode.DISARMED:
                reason = self.arming_refusal(est)
                if reason is None:
                    go(Mode.ARMED, "arm command")
        if self.mode is Mode.ARMED:
            go(Mode.FLYING, "first policy tick")
        if self.mode is Mode.FLYING and est.age_s > self.config.failsafe_timeout_s:
            go(Mode.FAILSAFE, "pose lost")
        run = self.mode is Mode.FLYING
        return Decision(self.mode, run, None, transitions)
