"""The landing the supervisor flies: level, a limited sink rate, down to the floor, on what is known.

Used by a FAILSAFE with `failsafe.action: land` (a pose lost, the geofence left) and by every
landing the runtime is asked for (a `disarm` in flight, a silent ground station).

**The law.** The PID cascade of `sim.controllers.pid` (the integral off) flown as a velocity
controller: its position target is put `v_set · kd / kp` ahead of the believed position, so
its PD law a = kp·e − kd·v becomes a = kd·(v_set − v), with v_set zero horizontally (brake to a
stop, hold level) and `failsafe.descent_rate_mps` down. The tilt it may command is
`failsafe.max_tilt_rad`; the heading is held as it was when the landing began. The attitude
loop is tuned for estimated rates (`PIDConfig.on_estimate`), as the runtime's `policy: pid`.

**The belief** it flies on: the estimate while the pose is fresh; otherwise the vehicle model
(`sim.dynamics.step`, the runtime's vehicle file) stepped from the last fresh estimate with the
motor commands actually sent, one control period at a time. Such a prediction knows the
torques the landing itself commands, so without a pose the vehicle stays upright and sinks as
long as the model is right, where a pose-only extrapolation (constant rates) would fly the
controller against a state that does not answer it. The model's floor (z = 0) is put at the
altitude the vehicle was armed at.

**Touchdown** without a pose: the belief has rested on the floor (within LANDED_ALTITUDE_M,
slower than LANDED_SPEED_MPS) for `failsafe.touchdown_s`; the supervisor then turns the motors
off (Condition.TOUCHDOWN). With a fresh pose the supervisor's own LANDED does it at once, and
`failsafe.land_timeout_s` bounds a landing whatever is known.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from estimation.estimator import StateEstimate
from firmware_py.config import FailsafeConfig
from sim import rotations
from sim.controllers.pid import PIDConfig, PIDController
from sim.dynamics import Model, full_state, step
from sim.state import POS, QUAT, RATE, VEL, world_velocity
from sim.vehicle import Vehicle

LANDED_ALTITUDE_M = 0.05
"""How far above the altitude it was armed at a vehicle still counts as landed [m]."""
LANDED_SPEED_MPS = 0.2
"""How fast a landed vehicle may still move [m/s] (mocap noise, a slide on touchdown)."""


def velocity_target(position: np.ndarray, velocity_set: np.ndarray, pid: PIDController) -> np.ndarray:
    """The position target [N, 3] that makes `pid`'s PD position law a velocity loop towards
    `velocity_set` [N, 3] (world NED, m/s) from `position` [N, 3]: position + v·kd/kp."""
    gains = pid.gains
    return position + velocity_set * (gains.pos_kd / gains.pos_kp)


class Landing:
    """The belief (fresh estimate or model prediction) and the landing's motor commands.

    `track(...)` every tick the vehicle flies (it keeps the belief), `begin()` when a landing
    starts, then `update(...)` each tick of the landing writes `command` in place (the
    supervisor hands that array out as its override) and `touched_down(...)` says whether the
    predicted belief has come to rest on the floor."""

    def __init__(self, vehicle: Vehicle, control_period_s: float, config: FailsafeConfig):
        self.config, self.vehicle = config, vehicle
        self.model = Model.from_vehicle(vehicle, control_period_s)
        self.pid = PIDController(vehicle, PIDConfig.on_estimate(
            control_period_s, position_ki=0.0, max_tilt_rad=config.max_tilt_rad))
        hover = vehicle.mass_kg * vehicle.gravity_mps2 / 4.0
        self.command = np.full(4, float(vehicle.actuator.command_for_thrust(np.array(hover))))
        """The landing's motor commands (4,), rewritten in place by `update`."""
        self.state = np.zeros((1, self.model.dim))
        """The belief, `sim.state` layout, z measured from the floor (ground_z_m)."""
        self.belief_t_s: float | None = None
        """When the belief holds (None: nothing known yet)."""
        self.predicted = False
        """The belief is the model's prediction, not a fresh estimate."""
        self.ground_z_m = 0.0
        """The floor's z [m, NED]: −(the altitude armed at)."""
        self.yaw_rad = 0.0
        """The heading held [rad]."""
        self.resting_since_s: float | None = None
        self._fresh: StateEstimate | None = None
        self._velocity_set = np.array([[0.0, 0.0, config.descent_rate_mps]])
        self.residual = None
        """Called when the prediction starts: the angular acceleration [rad/s², body] the flight's
        estimator found its vehicle model missing (`PoseEstimator.model_residual`), or None. The
        prediction carries it on as a constant torque: without it a weak motor, which the fresh
        poses showed, would be forgotten the moment they stop."""
        self._nominal = self.model

    def set_ground(self, altitude_m: float) -> None:
        """The floor is at altitude_m (h = −z): where the vehicle was armed."""
        self.ground_z_m = -float(altitude_m)

    def track(self, now_s: float, estimate: StateEstimate, fresh: bool, motors: np.ndarray | None) -> None:
        """Keep the belief: a fresh estimate replaces it (only remembered: no work on a tick
        with a pose); otherwise the model carries it from its time to now_s with `motors`,
        the command in force since (None: the landing's own last command)."""
        if fresh:
            self._fresh, self.predicted, self.belief_t_s = estimate, False, now_s
            return
        if self.belief_t_s is None:
            return
        if not self.predicted:
            self._seat(self._fresh)
            self.model = self._with_residual()
            self.predicted = True
        dt = now_s - self.belief_t_s
        if dt > 0.0:
            command = self.command if motors is None else motors
            self.state = step(self.model, self.state, np.asarray(command, dtype=float).reshape(1, 4), dt)
            self.belief_t_s = now_s

    def _with_residual(self):
        """The model a prediction steps: the vehicle's, plus the residual as a constant torque."""
        missed = None if self.residual is None else self.residual()
        if missed is None or not any(missed):
            return self._nominal
        own = self._nominal.bias_acc or (0.0, 0.0, 0.0)
        return dataclasses.replace(self._nominal, bias_acc=tuple(a + b for a, b in zip(own, missed)))

    def _seat(self, estimate: StateEstimate) -> None:
        rigid = np.zeros((1, 13))
        rigid[0, POS] = estimate.position
        rigid[0, 2] -= self.ground_z_m
        rigid[0, VEL] = estimate.velocity_body
        rigid[0, QUAT] = estimate.quaternion
        rigid[0, RATE] = estimate.rates
        self.state = full_state(self._nominal, rigid, self.command.reshape(1, 4))

    def belief(self) -> np.ndarray | None:
        """The believed state [1, dim] (z from the floor), or None before any pose."""
        if self.belief_t_s is None:
            return None
        if not self.predicted:
            self._seat(self._fresh)
        return self.state

    def begin(self) -> None:
        """A landing starts: the heading held as believed now, the touchdown clock cleared."""
        self.resting_since_s = None
        self.pid.reset()
        belief = self.belief()
        self.yaw_rad = 0.0 if belief is None else float(rotations.to_euler(belief[0, QUAT])[2])

    def update(self, now_s: float) -> np.ndarray:
        """This tick's landing commands (also left in `command`)."""
        belief = self.belief()
        if belief is None:                    # no pose ever: nothing to fly on (hover thrust)
            return self.command
        rigid = belief[:, :13]
        target = velocity_target(rigid[:, POS], self._velocity_set, self.pid)
        self.command[:] = self.pid.update(rigid, target, self.yaw_rad)[0]
        if not self._resting(rigid):
            self.resting_since_s = None
        elif self.resting_since_s is None:
            self.resting_since_s = now_s
        return self.command

    @staticmethod
    def _resting(rigid: np.ndarray) -> bool:
        speed_sq = float(np.sum(world_velocity(rigid)[0] ** 2))
        return -float(rigid[0, 2]) <= LANDED_ALTITUDE_M and speed_sq <= LANDED_SPEED_MPS ** 2

    def touched_down(self, now_s: float) -> bool:
        """The predicted belief has rested on the floor for touchdown_s (with a fresh pose the
        supervisor's LANDED decides instead)."""
        since = self.resting_since_s
        return self.predicted and since is not None and now_s - since >= self.config.touchdown_s
