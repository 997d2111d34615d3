"""The vehicle model as the estimator's prediction: `sim.dynamics` driven by the commands sent.

A pose-only filter must guess the accelerations between poses; the runtime knows them, up to
the model's error, because it chose the motor commands. `ModelPrediction` keeps the commands
the runtime sent, each with the time it was sent, and integrates the vehicle's state from
one time to another through them (zero-order hold, as the motors see them), with
`sim.dynamics.step_one`, the simulator's own single-vehicle maths: the prediction between
poses is the simulator's step.

The model is the vehicle file's, less what the runtime cannot drive: `battery_sag` needs
the battery's state, and `motor_delay` is a shift of the command times (the motors see a
command `delay` after it was sent) rather than a history in the state.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from sim.dynamics import Model, step_one
from sim.vehicle import Vehicle


def prediction_model(vehicle: Vehicle) -> tuple[Model, float]:
    """(the model the estimator integrates, the motor delay [s]) of `vehicle`."""
    effects = vehicle.effects
    delay = 0.0 if effects.motor_delay is None else float(np.max(effects.motor_delay.delay_s))
    drivable = dataclasses.replace(effects, motor_delay=None, battery_sag=None)
    return Model.from_vehicle(dataclasses.replace(vehicle, effects=drivable)), delay


class ModelPrediction:
    """The commands sent, and the state integrated through them (one vehicle, plain floats)."""

    __slots__ = ("model", "delay_s", "max_step_s", "commands", "idle", "motor_lag")

    def __init__(self, vehicle: Vehicle, max_step_s: float):
        if not (math.isfinite(max_step_s) and max_step_s > 0):
            raise ValueError(f"max_step_s = {max_step_s!r}: must be a positive number of seconds")
        self.model, self.delay_s = prediction_model(vehicle)
        self.max_step_s = max_step_s
        self.commands: deque[tuple[float, list[float]]] = deque()
        """(time the motors start to see it, command), oldest first."""
        self.idle = [self.model.cmd_min] * 4
        """What the motors run at before the first command: idle (what a disarmed runtime sends)."""
        self.motor_lag = self.model.dim > 13

    def reset(self) -> None:
        self.commands.clear()

    def sent(self, t_s: float, command) -> None:
        """The runtime sent `command` (four floats, the actuator's unit) to the motors at t_s."""
        t = t_s + self.delay_s
        commands = self.commands
        if commands and t <= commands[-1][0]:           # a clock that went back: start over
            commands.clear()
        commands.append((t, [float(c) for c in command]))

    def forget_before(self, t_s: float) -> None:
        """Drop the commands no integration from t_s onwards needs (the one in force at t_s stays)."""
        commands = self.commands
        while len(commands) > 1 and commands[1][0] <= t_s:
            commands.popleft()

    def in_force(self, t_s: float) -> list[float]:
        """The command the motors see at t_s."""
        current = self.idle
        for t, command in self.commands:
            if t > t_s:
                break
            current = command
        return current

    def changes_at(self, t_s: float) -> bool:
        """Whether a command begins exactly at t_s (an integration is split there anyway)."""
        for t, _ in reversed(self.commands):
            if t <= t_s:
                return t == t_s
        return False

    def integrate(self, x: list[float], t0: float, t1: float) -> list[float]:
        """The state x (model.dim floats, `sim.state` layout) at t0 carried to t1 ≥ t0 through
        the commands in force, split where a command changes; at most max_step_s per RK4 step."""
        model, max_step = self.model, self.max_step_s
        current, t = self.idle, t0
        for t_cmd, command in self.commands:
            if t_cmd <= t:
                current = command
                continue
            if t_cmd >= t1:
                break
            x = step_one(model, x, current, t_cmd - t, substeps=_pieces(t_cmd - t, max_step))
            current, t = command, t_cmd
        if t1 > t:
            x = step_one(model, x, current, t1 - t, substeps=_pieces(t1 - t, max_step))
        return x


def _pieces(h: float, max_step: float) -> int:
    return max(1, math.ceil(h / max_step - 1e-9))
