"""The cascaded PD position/attitude controller of thesis §3.5 and its allocation (eq. 3.19).

Position PD (+ a small, clamped integral) → desired acceleration → desired thrust and
attitude → attitude PD (+ an optional clamped integral against constant torques) → desired
torques → rotor thrusts by the inverse of the mixer → motor commands by the actuator's
inverse. Batched over a leading axis like the simulator; the gains are per unit inertia and
per unit mass, so one set serves any vehicle, and they are derived for the control period
(see `sim.controllers.gains`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim import rotations
from sim.controllers.gains import discrete_pd_gains
from sim.dynamics import ROTOR_X, ROTOR_Y
from sim.state import POS, QUAT, RATE
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class PIDConfig:
    """Tuning of the cascade; frequencies in rad/s, the rest SI."""

    period_s: float = 0.02
    """Control period the gains are derived for (zero-order hold)."""
    position_omega: float = 1.2
    """Natural frequency of the position loop; the thesis' Kp 1.5, Kd 2 is ω_n 1.22, ζ 0.82."""
    position_zeta: float = 0.85
    attitude_omega: float = 12.0
    """Natural frequency of roll and pitch; ten times the position loop, well below Nyquist."""
    attitude_zeta: float = 0.9
    yaw_omega: float = 3.0
    """Yaw is slow: the reaction torques give it about a tenth of the roll authority."""
    yaw_zeta: float = 1.0
    position_ki: float = 0.5
    """Integral gain [1/s³] against constant force errors (mass, thrust gain, wind)."""
    integral_zone_m: float = 0.3
    """Integrate this close to the target, so steps of a metre do not wind it up ..."""
    integral_settled_mps: float = 0.1
    """... or wherever the vehicle has settled (a force error holds it off the target)."""
    integral_limit_mps2: float = 2.0
    """Largest acceleration the integral may command."""
    attitude_ki_ratio: float = 0.0
    """Attitude integral gain per axis as ki = kp · ratio · ω_n [1/s³] (0: a pure PD, the thesis'
    cascade). It cancels a constant body torque — a weak or unequal motor, an offset centre of
    mass — that a PD only resists with a standing attitude error, which the position loop then
    has to fight through its own slow integral."""
    attitude_integral_zone_rad: float = 0.2
    """Integrate an axis only while its error is below this, so manoeuvres do not wind it up."""
    attitude_integral_limit_radps2: float = 20.0
    """Largest angular acceleration the attitude integral may command."""
    max_tilt_rad: float = 0.5
    max_horizontal_acc_mps2: float = 4.0
    max_vertical_acc_mps2: float = 4.0

    @classmethod
    def on_estimate(cls, period_s: float, **changes) -> PIDConfig:
        """The tuning for rates estimated from motion-capture poses (the flight runtime's
        `policy: pid` and its landing): roll/pitch at 6 rad/s, yaw at 1 rad/s. The defaults (12
        and 3 rad/s) are tuned on true rates; fed with rates estimated from 50 Hz poses with
        0.2° noise, 12 rad/s oscillates and falls, and the yaw derivative turns the noise of r
        into ±300 rad/s of motor chatter (yaw torque comes from thrust differences through
        cτ/ct ≈ 3 mm). At 6 and 1 rad/s square_z's steady-state errors stay within 5 mm offline
        (sim dynamics, the runtime's estimator, σ 0.5 mm and 0.2°). The attitude integral stays
        off: with it (ratio 0.25) a weak motor is cancelled, but on the nominal vehicle the
        square's waypoints settle 2.9 cm off instead of 0.3 cm (true states, 10 s a waypoint)."""
        return cls(**{"period_s": period_s, "attitude_omega": 6.0, "yaw_omega": 1.0, **changes})


@dataclass(frozen=True)
class Gains:
    """Gains per unit mass (position) and per unit inertia (attitude) for one period."""

    pos_kp: float
    pos_kd: float
    att_kp: np.ndarray
    att_kd: np.ndarray
    att_ki: np.ndarray

    @classmethod
    def derive(cls, config: PIDConfig) -> Gains:
        t = config.period_s
        pos_kp, pos_kd = discrete_pd_gains(t, config.position_omega, config.position_zeta)
        att_kp, att_kd = discrete_pd_gains(t, config.attitude_omega, config.attitude_zeta)
        yaw_kp, yaw_kd = discrete_pd_gains(t, config.yaw_omega, config.yaw_zeta)
        ratio = config.attitude_ki_ratio
        att_ki = ratio * np.array([att_kp * config.attitude_omega, att_kp * config.attitude_omega,
                                   yaw_kp * config.yaw_omega])
        return cls(pos_kp, pos_kd, np.array([att_kp, att_kp, yaw_kp]), np.array([att_kd, att_kd, yaw_kd]),
                   att_ki)


def mixer_matrix(vehicle: Vehicle) -> np.ndarray:
    """M [4, 4] with (T, τx, τy, τz) = M · (T1, …, T4) (SPEC §4)."""
    arm = vehicle.arm_m
    return np.array([
        [1.0, 1.0, 1.0, 1.0],
        [-arm * y for y in ROTOR_Y],
        [arm * x for x in ROTOR_X],
        [vehicle.actuator.torque_per_thrust() * s for s in vehicle.spin],
    ])


def allocate(vehicle: Vehicle, allocation: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """Motor commands [N, 4] for desired (T, τx, τy, τz) [N, 4], thesis eq. 3.19.

    When a rotor would leave its range the collective thrust gives way first, so the
    attitude torques — which keep the vehicle upright — are kept where possible.
    """
    act = vehicle.actuator
    t_min = float(act.thrust(np.array(act.min)))
    t_max = float(act.thrust(np.array(act.max)))
    thrust = wrench @ allocation.T
    over = np.maximum(thrust.max(axis=1, keepdims=True) - t_max, 0.0)
    under = np.maximum(t_min - thrust.min(axis=1, keepdims=True), 0.0)
    thrust = np.clip(thrust - over + under, t_min, t_max)
    return act.command_for_thrust(thrust)


@dataclass
class PIDController:
    """Position → attitude → motors; `update` takes measured states, returns commands."""

    vehicle: Vehicle
    config: PIDConfig = field(default_factory=PIDConfig)

    def __post_init__(self) -> None:
        self.gains = Gains.derive(self.config)
        self.allocation = np.linalg.inv(mixer_matrix(self.vehicle))
        self.inertia = np.array(self.vehicle.inertia_kgm2)
        self.integral: np.ndarray | None = None
        self.attitude_integral: np.ndarray | None = None

    def reset(self) -> None:
        self.integral = None
        self.attitude_integral = None

    def update(self, state: np.ndarray, target: np.ndarray, yaw_target: float = 0.0) -> np.ndarray:
        """Commands [N, 4] for states [N, ≥13] (sim.state layout) and targets [N, 3] NED."""
        cfg, gains, veh = self.config, self.gains, self.vehicle
        g, mass = veh.gravity_mps2, veh.mass_kg
        quat = state[:, QUAT]
        rot = rotations.rotation_matrix(quat)
        error = target - state[:, POS]
        velocity = np.einsum("nij,nj->ni", rot, state[:, 3:6])
        if self.integral is None:
            self.integral = np.zeros_like(error)
        near = ((np.linalg.norm(error, axis=1, keepdims=True) < cfg.integral_zone_m)
                | (np.linalg.norm(velocity, axis=1, keepdims=True) < cfg.integral_settled_mps))
        limit = cfg.integral_limit_mps2 / max(cfg.position_ki, 1e-12)
        self.integral = np.where(near, np.clip(self.integral + error * cfg.period_s, -limit, limit),
                                 self.integral)
        acc = gains.pos_kp * error - gains.pos_kd * velocity + cfg.position_ki * self.integral
        horizontal = np.linalg.norm(acc[:, :2], axis=1, keepdims=True)
        acc[:, :2] *= np.minimum(1.0, cfg.max_horizontal_acc_mps2 / np.maximum(horizontal, 1e-12))
        acc[:, 2] = np.clip(acc[:, 2], -cfg.max_vertical_acc_mps2, cfg.max_vertical_acc_mps2)

        # Thrust direction: (T/m) R e_z = g e_z − a; resolve it in the heading frame.
        c, s = np.cos(yaw_target), np.sin(yaw_target)
        forward = c * acc[:, 0] + s * acc[:, 1]
        right = -s * acc[:, 0] + c * acc[:, 1]
        down = g - acc[:, 2]
        pitch_des = np.clip(np.arctan2(-forward, down), -cfg.max_tilt_rad, cfg.max_tilt_rad)
        roll_des = np.clip(np.arctan2(right * np.cos(pitch_des), down), -cfg.max_tilt_rad, cfg.max_tilt_rad)
        thrust = mass * np.sqrt(forward**2 + right**2 + down**2)

        euler = rotations.to_euler(quat)
        att_error = np.stack([roll_des, pitch_des, np.full_like(roll_des, yaw_target)], axis=1) - euler
        att_error[:, 2] = (att_error[:, 2] + np.pi) % (2 * np.pi) - np.pi
        rates = state[:, RATE]
        alpha = gains.att_kp * att_error - gains.att_kd * rates
        if cfg.attitude_ki_ratio > 0.0:
            alpha += self._attitude_integral(att_error, near)
        torque = self.inertia * alpha + np.cross(rates, self.inertia * rates)
        wrench = np.concatenate([thrust[:, None], torque], axis=1)
        return allocate(veh, self.allocation, wrench)

    def _attitude_integral(self, att_error: np.ndarray, near: np.ndarray) -> np.ndarray:
        """The integral's angular acceleration [N, 3]. It integrates where the position integral
        does (`near` [N, 1]: close to the target or settled), each axis inside its zone: in a
        transit the attitude lags its changing set-point, and integrating that lag would
        overshoot the attitude and delay the arrival."""
        cfg, ki = self.config, self.gains.att_ki
        if self.attitude_integral is None:
            self.attitude_integral = np.zeros_like(att_error)
        limit = cfg.attitude_integral_limit_radps2 / np.maximum(ki, 1e-12)
        inside = near & (np.abs(att_error) < cfg.attitude_integral_zone_rad)
        self.attitude_integral = np.where(
            inside, np.clip(self.attitude_integral + att_error * cfg.period_s, -limit, limit),
            self.attitude_integral)
        return ki * self.attitude_integral
