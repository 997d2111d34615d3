"""What the policy sees of N vehicles: motion-capture noise, latency, estimated velocities.

A motion-capture pipeline measures the pose only. `Sensing` turns true states into the
kinematics an observation is built from:

1. the pose is measured with Gaussian noise: position + N(0, σ_p) per axis, attitude
   rotated by a small body rotation vector N(0, σ_a) per axis;
2. the measurement reaches the policy `latency_ticks` control periods late, plus its episode's
   fault latency (`training.faults`; the runtime estimator gets that one in the pose's stamp,
   as the runtime learns it from the frame's source time), and a lost frame (a fault too)
   never arrives: the last one that did stays in view, or the runtime estimator predicts;
3. velocities and rates are either the true ones of that (delayed) tick, or — with
   `estimated_velocities` — finite differences of consecutive delayed poses smoothed by
   a first-order filter v̂ ← v̂ + α (v_diff − v̂), α = dt / (τ + dt). A stand-in for the
   runtime's real estimator, that keeps the policy from relying on perfect velocities;
4. or — with `runtime_estimator` — everything (position, attitude, velocities, rates) is
   what the runtime's own estimator (`estimation.estimator.PoseEstimator`, default
   tuning) makes of the delayed measured poses, one estimator per vehicle, warmed up on
   half a second of the resting vehicle's poses as the runtime's is before arming. The
   policy then learns on the estimate it will fly on, lag and noise included.

Noise comes in blocks drawn from each vehicle's own generator, so a vehicle's stream does
not depend on how many others share the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim import rotations
from sim.state import POS, QUAT, RATE, VEL

WARMUP_TICKS = 25
"""Poses of the resting vehicle a runtime estimator takes before an episode starts."""

NOISE_BLOCK = 256
"""Ticks of noise drawn at once per vehicle."""


@dataclass(frozen=True)
class ObservationNoise:
    """Motion-capture imperfections; all off by default."""

    position_sigma_m: float = 0.0
    """Standard deviation of the measured position, per axis [m]."""
    attitude_sigma_rad: float = 0.0
    """Standard deviation of the attitude error, per body axis [rad]."""
    latency_ticks: int = 0
    """Control periods between a measurement and the observation built from it."""

    def __post_init__(self):
        if self.position_sigma_m < 0 or self.attitude_sigma_rad < 0:
            raise ValueError(f"noise sigmas must be >= 0, got {self}")
        if int(self.latency_ticks) != self.latency_ticks or self.latency_ticks < 0:
            raise ValueError(f"noise.latency_ticks must be a whole number >= 0, got {self.latency_ticks!r}")

    @property
    def noisy(self) -> bool:
        return self.position_sigma_m > 0 or self.attitude_sigma_rad > 0


def perturb_pose(position: np.ndarray, quat: np.ndarray, noise: np.ndarray,
                 sigma_pos: float, sigma_att: float) -> tuple[np.ndarray, np.ndarray]:
    """A measured pose from the true one and standard normals noise [N, 6]."""
    position = position + sigma_pos * noise[:, :3]
    half = 0.5 * sigma_att * noise[:, 3:]
    dq = np.concatenate([np.ones((len(half), 1)), half], axis=1)   # small rotation, body frame
    return position, rotations.normalize(rotations.multiply(quat, dq))


def rates_from_quaternions(q_prev: np.ndarray, q_next: np.ndarray, dt: float) -> np.ndarray:
    """Body rates that turn q_prev into q_next in dt: the rotation vector of q_prev* ⊗ q_next, / dt."""
    dq = rotations.multiply(rotations.conjugate(q_prev), q_next)
    dq = np.where(dq[:, :1] < 0.0, -dq, dq)                         # the short way round
    vec = dq[:, 1:]
    norm = np.linalg.norm(vec, axis=1, keepdims=True)
    angle = 2.0 * np.arctan2(norm, dq[:, :1])
    scale = np.where(norm > 1e-12, angle / np.maximum(norm, 1e-300), 2.0)
    return vec * scale / dt


class RuntimeEstimation:
    """One runtime `PoseEstimator` per vehicle; `kinematics` as `Sensing.kinematics` gives them."""

    def __init__(self, n: int, dt: float, prediction_vehicle=None):
        from estimation.estimator import EstimatorConfig, PoseEstimator, PoseSample

        self.dt = dt
        self.predicts_with_vehicle = prediction_vehicle is not None
        self.config = EstimatorConfig(prediction="vehicle" if self.predicts_with_vehicle else "pose")
        """The runtime estimator's tuning: the default, with `prediction: vehicle` when given one."""
        self.estimators = [PoseEstimator(self.config, prediction_vehicle) for _ in range(n)]
        self.t = np.zeros(n)
        self.out = np.zeros((4, n, 3))          # position, body velocity, euler, body rates
        self._sample = PoseSample

    def feed(self, i: int, pose: np.ndarray, latency_ticks: int = 0) -> None:
        """Vehicle i's measured pose (x y z qw qx qy qz), arriving at its current tick and
        measured `latency_ticks` control periods before it."""
        t = float(self.t[i])
        sample = self._sample(0, 0, pose[:3], pose[3:7], t, t - latency_ticks * self.dt)
        self._publish(i, self.estimators[i].update(sample, t))

    def predict(self, i: int) -> None:
        """Vehicle i's tick without a pose: the estimator's prediction."""
        self._publish(i, self.estimators[i].update(None, float(self.t[i])))

    def _publish(self, i: int, estimate) -> None:
        out = self.out
        out[0, i], out[1, i] = estimate.position, estimate.velocity_body
        out[2, i], out[3, i] = estimate.euler, estimate.rates

    def reset(self, i: int, warmup: np.ndarray) -> None:
        """Start vehicle i afresh on its poses [K, 7] of the ticks −(K−1)…0, oldest first."""
        self.estimators[i].reset()
        for k, pose in enumerate(warmup):
            self.t[i] = (k - len(warmup) + 1) * self.dt
            self.feed(i, pose)

    def commands_sent(self, command: np.ndarray) -> None:
        """Each vehicle's motor command [N, 4] sent at its current tick."""
        for i, estimator in enumerate(self.estimators):
            estimator.command_sent(float(self.t[i]), command[i].tolist())

    def update(self, poses: np.ndarray, latency_ticks: np.ndarray | None = None,
               lost: np.ndarray | None = None) -> None:
        """Every vehicle's pose [N, 7] arriving at the next tick, measured `latency_ticks` [N]
        control periods before it (its stamp); a `lost` one [N] (bool) is not fed, and the
        estimator predicts."""
        self.t += self.dt
        for i in range(len(poses)):
            if lost is not None and lost[i]:
                self.predict(i)
            else:
                self.feed(i, poses[i], 0 if latency_ticks is None else int(latency_ticks[i]))


class Sensing:
    """The measurement chain of N vehicles; `reset` some, `update` all once per tick."""

    def __init__(self, n: int, noise: ObservationNoise, estimated: bool, filter_tau_s: float,
                 dt: float, measure_position: bool = True, runtime_estimator: bool = False,
                 extra_latency_max: int = 0, prediction_vehicle=None):
        self.noise, self.estimated, self.dt = noise, estimated, dt
        self.runtime = RuntimeEstimation(n, dt, prediction_vehicle) if runtime_estimator else None
        self.alpha = dt / (filter_tau_s + dt)
        self.sigma_pos = noise.position_sigma_m if measure_position else 0.0
        self.sigma_att = noise.attitude_sigma_rad
        depth = noise.latency_ticks + extra_latency_max + 1
        # each slot: measured position (3), quaternion (4), true u v w (3), true p q r (3), euler (3),
        # lost (1: the pose of that tick never arrived)
        self.history = np.zeros((n, depth, 17))
        self.head = 0
        self.latency = np.full(n, noise.latency_ticks, dtype=int)
        """Each vehicle's latency [control periods]: the configured one plus its episode's fault."""
        self.noise_scale = np.ones(n)
        """Each vehicle's factor on the noise σ (its episode's fault)."""
        self.prev_pose = np.zeros((n, 7))
        self.vel_world_est = np.zeros((n, 3))
        self.rate_est = np.zeros((n, 3))
        self.block = np.zeros((n, NOISE_BLOCK, 6))
        self.used = np.full(n, NOISE_BLOCK)
        self.rngs: list[np.random.Generator | None] = [None] * n
        self._all = np.arange(n)

    def _draw(self, index: np.ndarray) -> np.ndarray:
        """The next standard normals [len(index), 6], each vehicle from its own stream."""
        if not (self.sigma_pos > 0 or self.sigma_att > 0):
            return np.zeros((len(index), 6))
        for i in index[self.used[index] >= NOISE_BLOCK]:
            self.block[i] = self.rngs[i].standard_normal((NOISE_BLOCK, 6))
            self.used[i] = 0
        out = self.block[index, self.used[index]]
        self.used[index] += 1
        return out

    def _measure(self, state: np.ndarray, index: np.ndarray, euler: np.ndarray | None = None) -> np.ndarray:
        """Measurements [len(index), 16] of the vehicles `index`, whose states are `state`.

        `euler` (of the true attitude) saves recomputing it when the attitude is noise-free.
        """
        pos, quat = state[:, POS], state[:, QUAT]
        if self.sigma_pos > 0 or self.sigma_att > 0:
            scale = self.noise_scale[index, None]
            pos, quat = perturb_pose(pos, quat, self._draw(index), self.sigma_pos * scale,
                                     self.sigma_att * scale)
        if euler is None or self.sigma_att > 0:
            euler = rotations.to_euler(quat)
        return np.concatenate([pos, quat, state[:, VEL], state[:, RATE], euler,
                               np.zeros((len(index), 1))], axis=1)

    def reset(self, index: np.ndarray, state: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Vehicles `index` start afresh at `state` [len(index), dim]; rngs: their noise streams."""
        for i, rng in zip(index, rngs):
            self.rngs[i] = rng
        self.used[index] = NOISE_BLOCK                               # a fresh stream: a fresh block
        sample = self._measure(state, index)
        self.history[index] = sample[:, None, :]
        self.prev_pose[index] = sample[:, :7]
        self.vel_world_est[index] = 0.0
        self.rate_est[index] = 0.0
        if self.runtime is not None:        # the resting vehicle's poses before the episode
            warmup = [self._measure(state, index)[:, :7] for _ in range(WARMUP_TICKS - 1)]
            warmup.append(sample[:, :7])
            stacked = np.stack(warmup, axis=1)
            for j, i in enumerate(index):
                self.runtime.reset(int(i), stacked[j])

    def update(self, state: np.ndarray, euler: np.ndarray | None = None,
               lost: np.ndarray | None = None) -> None:
        """Take this tick's measurement of every vehicle and advance the estimator; `lost` [N]
        (bool): whose pose of this tick never arrives (the last one that did stays in view)."""
        sample = self._measure(state, self._all, euler)
        if lost is not None and lost.any():
            sample[lost, :16] = self.history[lost, self.head, :16]
            sample[lost, 16] = 1.0
        self.head = (self.head + 1) % self.history.shape[1]
        self.history[:, self.head] = sample
        if self.estimated:
            pose = self.delayed()[:, :7].copy()
            vel_raw = (pose[:, :3] - self.prev_pose[:, :3]) / self.dt
            rate_raw = rates_from_quaternions(self.prev_pose[:, 3:], pose[:, 3:], self.dt)
            self.vel_world_est += self.alpha * (vel_raw - self.vel_world_est)
            self.rate_est += self.alpha * (rate_raw - self.rate_est)
            self.prev_pose = pose
        if self.runtime is not None:
            delayed = self.delayed()
            stamped = self.latency - self.noise.latency_ticks       # the fault's latency is in the stamp
            self.runtime.update(delayed[:, :7], stamped, delayed[:, 16] > 0.5)

    def commands_sent(self, command: np.ndarray) -> None:
        """The motor commands [N, 4] sent this tick (a vehicle-model prediction flies on them)."""
        if self.runtime is not None and self.runtime.predicts_with_vehicle:
            self.runtime.commands_sent(command)

    def delayed(self) -> np.ndarray:
        """The measurement the policy gets now [N, 17]: each vehicle's of `latency` ticks ago."""
        return self.history[self._all, (self.head - self.latency) % self.history.shape[1]]

    def kinematics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(position, body velocity, euler, body rates) [N, 3] each, as the policy sees them."""
        if self.runtime is not None:
            return tuple(self.runtime.out)
        m = self.delayed()
        pos, quat = m[:, :3], m[:, 3:7]
        if self.estimated:
            rot = rotations.rotation_matrix(quat)
            vel = np.einsum("nji,nj->ni", rot, self.vel_world_est)     # Rᵀ v_world
            rates = self.rate_est
        else:
            vel, rates = m[:, 7:10], m[:, 10:13]
        return pos, vel, m[:, 13:16], rates

