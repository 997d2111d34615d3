"""Body velocities and rates from motion-capture poses alone (the build without an IMU).

Two small Kalman filters, each the same three-state model per axis, (value, rate,
acceleration), with the acceleration decaying at time constant τ (Singer 1970,
"Estimating optimal tracking filter performance for manned maneuvering targets",
IEEE Trans. AES-6(4)) and white jerk as process noise:

- position: x, y, z in the world frame → world velocity → body (u, v, w) by the attitude;
- attitude: a multiplicative filter: a nominal quaternion q̂, and per body axis the
  error angle (folded into q̂ at every correction), the body rate and its derivative.
  The pose's attitude enters as the rotation vector of q̂* ⊗ q_measured.

The three axes of a filter share one model, one measurement noise and one dt, so they
share one covariance: a gain is computed once per pose for all three. Poses enter at
their own measurement time (`PoseSample.t_measured_s`), so irregular arrivals and lost
frames only change dt. `update(sample, t_tick_s)` then predicts from the last pose to
the tick (latency compensation; with no new pose, flying on the prediction). Beyond
`max_predict_s` the prediction is held and the estimate is not valid. A pose far from
the prediction restarts that filter at the pose; a pose the validator re-seated the
stream on (`PoseSample.reseated`: a relocation, a restarted sender) restarts both.

Plain floats, no per-tick numpy work except the arrays of the returned estimate: this
runs every tick of a Raspberry Pi's control loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from schema import POSITIVE, param


@dataclass(frozen=True)
class EstimatorConfig:
    """Tuning of the pose-only state estimator (this module); every value positive."""

    position_sigma_m: float = param(0.0005, **POSITIVE, unit="m",
                                    doc="measurement noise of the position, per axis")
    attitude_sigma_rad: float = param(0.0035, **POSITIVE, unit="rad",
                                      doc="measurement noise of the attitude, per body axis")
    position_jerk_psd: float = param(1.0, **POSITIVE, unit="m²/s⁵",
                                     doc="process noise: spectral density of the jerk")
    attitude_jerk_psd: float = param(100.0, **POSITIVE, unit="rad²/s⁵",
                                     doc="process noise: spectral density of the angular jerk")
    position_accel_tau_s: float = param(0.3, **POSITIVE, unit="s",
                                        doc="the acceleration decays with this time constant (Singer model)")
    attitude_accel_tau_s: float = param(0.1, **POSITIVE, unit="s",
                                        doc="the angular acceleration decays with this time constant")
    max_predict_s: float = param(0.5, **POSITIVE, unit="s",
                                 doc="predict at most this far past the last pose; an older estimate is "
                                     "not valid")
    reinit_position_m: float = param(0.5, **POSITIVE, unit="m",
                                     doc="a pose this far from the prediction restarts the position filter "
                                         "there")
    reinit_attitude_rad: float = param(0.5, **POSITIVE, unit="rad",
                                       doc="an attitude this far from the prediction restarts the attitude "
                                           "filter there")


@dataclass(frozen=True, slots=True)
class PoseSample:
    """One accepted motion-capture pose."""

    t_source_ns: int
    """Source timestamp [ns, the sender's clock]."""
    frame: int
    """The sender's frame number."""
    position: np.ndarray
    """x, y, z [m, NED] (3,)."""
    quaternion: np.ndarray
    """qw, qx, qy, qz, body → NED, unit (4,)."""
    t_receive_s: float
    """When it arrived [s, the runtime's clock]."""
    t_measured_s: float | None = None
    """When it was measured, in the runtime's clock (the receiver estimates it from the source
    timestamp); None: taken as t_receive_s."""
    reseated: bool = False
    """The stream was re-seated on this pose (a relocation, a restarted sender): what came
    before does not continue into it."""

    def __post_init__(self):
        if self.t_measured_s is None:
            object.__setattr__(self, "t_measured_s", self.t_receive_s)


INITIAL_RATE_SIGMA = 2.0
"""Prior standard deviation of a (angular) velocity before the second pose [m/s, rad/s]."""
INITIAL_ACCEL_SIGMA = 10.0
"""Prior standard deviation of a (angular) acceleration [m/s², rad/s²]."""


@dataclass(frozen=True, slots=True)
class StateEstimate:
    """The vehicle's state at one tick, predicted from the poses received until then."""

    t_s: float
    """The tick time it is predicted to [s, the runtime's clock]."""
    position: np.ndarray
    """x, y, z [m, NED]."""
    quaternion: np.ndarray
    """qw, qx, qy, qz, body → NED."""
    euler: np.ndarray
    """φ, θ, ψ [rad] (ZYX)."""
    velocity_ned: np.ndarray
    """World velocity [m/s] (what LOCAL_POSITION_NED reports)."""
    velocity_body: np.ndarray
    """u, v, w [m/s, body FRD]."""
    rates: np.ndarray
    """p, q, r [rad/s, body]."""
    age_s: float
    """Tick time − measurement time of the last pose (inf before the first)."""
    valid: bool
    """A pose has arrived and the prediction horizon is within max_predict_s."""

    COLUMNS = ("est_x", "est_y", "est_z", "est_qw", "est_qx", "est_qy", "est_qz", "est_phi", "est_theta",
               "est_psi", "est_vn", "est_ve", "est_vd", "est_u", "est_v", "est_w", "est_p", "est_q", "est_r",
               "est_age_s", "est_valid")
    """Log column names of `row()`."""

    def row(self) -> tuple[float, ...]:
        """The values of COLUMNS, for a flight log row."""
        return (*self.position, *self.quaternion, *self.euler, *self.velocity_ned, *self.velocity_body,
                *self.rates, self.age_s, float(self.valid))


# --- quaternion helpers on plain floats (scalar first, as sim.rotations) -------------------------


def _mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _exp(vx: float, vy: float, vz: float):
    """The unit quaternion of the rotation vector (vx, vy, vz)."""
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    if angle < 1e-9:
        return (1.0, 0.5 * vx, 0.5 * vy, 0.5 * vz)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), s * vx, s * vy, s * vz)


def _log_of_difference(a, b):
    """The rotation vector of a* ⊗ b, the short way round (body frame of a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    w = aw * bw + ax * bx + ay * by + az * bz
    x = aw * bx - ax * bw - ay * bz + az * by
    y = aw * by + ax * bz - ay * bw - az * bx
    z = aw * bz - ax * by + ay * bx - az * bw
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 * math.atan2(n, w) / n if n > 1e-12 else 2.0
    return scale * x, scale * y, scale * z


def _normalised(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


# --- the shared per-axis model ------------------------------------------------------------------


def singer_transition(dt: float, tau_s: float) -> tuple[float, float, float]:
    """(f02, f12, f22) of F = [[1, dt, f02], [0, 1, f12], [0, 0, f22]]: acceleration decaying
    as exp(−t/τ); for τ → ∞ the constant-acceleration model."""
    beta = 1.0 / tau_s
    x = beta * dt
    e = math.exp(-x)
    if x < 1e-2:                           # the closed form cancels; its series does not
        f02 = dt * dt * (0.5 - x / 6.0 + x * x / 24.0 - x * x * x / 120.0)
    else:
        f02 = (x - 1.0 + e) / (beta * beta)
    return f02, -math.expm1(-x) / beta, e


class AxisModel:
    """The shared covariance of three identical axes (value, rate, acceleration) and its
    predict/correct steps; the states themselves live with the caller."""

    __slots__ = ("p", "tau_s", "jerk_psd", "r", "p0")

    def __init__(self, sigma: float, jerk_psd: float, tau_s: float):
        self.tau_s, self.jerk_psd, self.r = tau_s, jerk_psd, sigma * sigma
        self.p0 = (self.r, 0.0, 0.0, INITIAL_RATE_SIGMA**2, 0.0, INITIAL_ACCEL_SIGMA**2)
        self.p = self.p0
        """Upper triangle (p00, p01, p02, p11, p12, p22)."""

    def reset(self) -> None:
        self.p = self.p0

    def predict(self, dt: float) -> tuple[float, float, float]:
        """P ← F P Fᵀ + Q over dt; returns F's (f02, f12, f22) for the states."""
        f02, f12, e = singer_transition(dt, self.tau_s)
        p00, p01, p02, p11, p12, p22 = self.p
        a00 = p00 + dt * p01 + f02 * p02
        a01 = p01 + dt * p11 + f02 * p12
        a02 = p02 + dt * p12 + f02 * p22
        a11 = p11 + f12 * p12
        a12 = p12 + f12 * p22
        q = self.jerk_psd
        dt2 = dt * dt
        dt3 = dt2 * dt
        self.p = (a00 + dt * a01 + f02 * a02 + q * dt3 * dt2 / 20.0,
                  a01 + f12 * a02 + q * dt2 * dt2 / 8.0,
                  e * a02 + q * dt3 / 6.0,
                  a11 + f12 * a12 + q * dt3 / 3.0,
                  e * a12 + q * dt2 / 2.0,
                  e * e * p22 + q * dt)
        return f02, f12, e

    def correct(self) -> tuple[float, float, float]:
        """The gain K for a measurement of the value; P ← (I − K H) P."""
        p00, p01, p02, p11, p12, p22 = self.p
        s = p00 + self.r
        k0, k1, k2 = p00 / s, p01 / s, p02 / s
        self.p = (p00 - k0 * p00, p01 - k0 * p01, p02 - k0 * p02, p11 - k1 * p01, p12 - k1 * p02,
                  p22 - k2 * p02)
        return k0, k1, k2


class PoseEstimator:
    """Position, attitude, their rates and accelerations from poses; `update` once a tick."""

    def __init__(self, config: EstimatorConfig | None = None):
        self.config = c = config or EstimatorConfig()
        self.position_model = AxisModel(c.position_sigma_m, c.position_jerk_psd, c.position_accel_tau_s)
        self.attitude_model = AxisModel(c.attitude_sigma_rad, c.attitude_jerk_psd, c.attitude_accel_tau_s)
        self.reset()

    def reset(self) -> None:
        """Forget everything (before the first pose the estimate is not valid)."""
        self.t_last_s: float | None = None
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.acc = [0.0, 0.0, 0.0]
        self.quat = (1.0, 0.0, 0.0, 0.0)
        self.rate = [0.0, 0.0, 0.0]
        self.ang_acc = [0.0, 0.0, 0.0]
        self.position_model.reset()
        self.attitude_model.reset()
        self.poses = 0
        self.stale = 0
        """Poses ignored because they were not newer than the last one."""
        self.reinits = 0
        """Filters restarted by a pose far from the prediction."""

    # --- corrections ---------------------------------------------------------------------------

    def correct(self, sample: PoseSample) -> None:
        """Take one pose at its measurement time."""
        t = sample.t_measured_s
        measured_pos = sample.position.tolist()
        measured_quat = tuple(sample.quaternion.tolist())
        if self.t_last_s is None:
            self.t_last_s, self.pos, self.quat = t, measured_pos, measured_quat
            self.poses += 1
            return
        if sample.reseated:
            self._restart(t, measured_pos, measured_quat)
            return
        dt = t - self.t_last_s
        if not dt > 0.0:
            self.stale += 1
            return
        self.t_last_s = t
        self.poses += 1
        self._correct_position(dt, measured_pos)
        self._correct_attitude(dt, measured_quat)

    def _restart(self, t: float, position: list[float], quaternion: tuple[float, ...]) -> None:
        """Both filters begin again at a pose the validator re-seated the stream on (velocity
        and rates kept: the body did not change its motion, the stream its reference)."""
        self.t_last_s, self.pos, self.quat = t, position, quaternion
        self.acc, self.ang_acc = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        self.position_model.reset()
        self.attitude_model.reset()
        self.poses += 1
        self.reinits += 1

    def _correct_position(self, dt: float, measured: list[float]) -> None:
        f02, f12, e = self.position_model.predict(dt)
        (x, y, z), (vx, vy, vz), (ax, ay, az) = self.pos, self.vel, self.acc
        x, y, z = x + dt * vx + f02 * ax, y + dt * vy + f02 * ay, z + dt * vz + f02 * az
        vx, vy, vz = vx + f12 * ax, vy + f12 * ay, vz + f12 * az
        ax, ay, az = e * ax, e * ay, e * az
        ex, ey, ez = measured[0] - x, measured[1] - y, measured[2] - z
        if ex * ex + ey * ey + ez * ez > self.config.reinit_position_m ** 2:
            self.pos, self.vel, self.acc = measured, [vx, vy, vz], [0.0, 0.0, 0.0]
            self.position_model.reset()
            self.reinits += 1
            return
        k0, k1, k2 = self.position_model.correct()
        self.pos = [x + k0 * ex, y + k0 * ey, z + k0 * ez]
        self.vel = [vx + k1 * ex, vy + k1 * ey, vz + k1 * ez]
        self.acc = [ax + k2 * ex, ay + k2 * ey, az + k2 * ez]

    def _correct_attitude(self, dt: float, measured: tuple[float, ...]) -> None:
        f02, f12, e = self.attitude_model.predict(dt)
        (p, q, r), (bx, by, bz) = self.rate, self.ang_acc
        predicted = _mul(self.quat, _exp(dt * p + f02 * bx, dt * q + f02 * by, dt * r + f02 * bz))
        p, q, r = p + f12 * bx, q + f12 * by, r + f12 * bz
        bx, by, bz = e * bx, e * by, e * bz
        ex, ey, ez = _log_of_difference(predicted, measured)
        if ex * ex + ey * ey + ez * ez > self.config.reinit_attitude_rad ** 2:
            self.quat, self.rate, self.ang_acc = measured, [p, q, r], [0.0, 0.0, 0.0]
            self.attitude_model.reset()
            self.reinits += 1
            return
        k0, k1, k2 = self.attitude_model.correct()
        self.quat = _normalised(_mul(predicted, _exp(k0 * ex, k0 * ey, k0 * ez)))
        self.rate = [p + k1 * ex, q + k1 * ey, r + k1 * ez]
        self.ang_acc = [bx + k2 * ex, by + k2 * ey, bz + k2 * ez]

    # --- the tick ----------------------------------------------------------------------------

    def update(self, sample: PoseSample | None, t_tick_s: float) -> StateEstimate:
        """Take this tick's new pose (None: none arrived) and predict to the tick time."""
        if sample is not None:
            self.correct(sample)
        return self.predict(t_tick_s)

    def predict(self, t_tick_s: float) -> StateEstimate:
        """The state at t_tick_s from the last pose, the filters unchanged."""
        if self.t_last_s is None:
            values = np.full(19, math.nan)
            return StateEstimate(t_tick_s, values[0:3], values[3:7], values[7:10], values[10:13],
                                 values[13:16], values[16:19], math.inf, False)
        age = t_tick_s - self.t_last_s
        limit = self.config.max_predict_s
        h = limit if age > limit else (age if age > 0.0 else 0.0)
        pf02, pf12, _ = singer_transition(h, self.config.position_accel_tau_s)
        af02, af12, _ = singer_transition(h, self.config.attitude_accel_tau_s)
        (x, y, z), (vn, ve, vd), (ax, ay, az) = self.pos, self.vel, self.acc
        (p, q, r), (bx, by, bz) = self.rate, self.ang_acc
        x, y, z = x + h * vn + pf02 * ax, y + h * ve + pf02 * ay, z + h * vd + pf02 * az
        turn = _exp(h * p + af02 * bx, h * q + af02 * by, h * r + af02 * bz)
        vn, ve, vd = vn + pf12 * ax, ve + pf12 * ay, vd + pf12 * az
        p, q, r = p + af12 * bx, q + af12 * by, r + af12 * bz
        qw, qx, qy, qz = _normalised(_mul(self.quat, turn))
        # v_body = Rᵀ v_world, R of (qw, qx, qy, qz) as sim.rotations.rotation_entries
        ww, xx, yy, zz = qw * qw, qx * qx, qy * qy, qz * qz
        wx, wy, wz, xy, xz, yz = qw * qx, qw * qy, qw * qz, qx * qy, qx * qz, qy * qz
        r00, r01, r02 = ww + xx - yy - zz, 2 * (xy - wz), 2 * (xz + wy)
        r10, r11, r12 = 2 * (xy + wz), ww - xx + yy - zz, 2 * (yz - wx)
        r20, r21, r22 = 2 * (xz - wy), 2 * (yz + wx), ww - xx - yy + zz
        u = r00 * vn + r10 * ve + r20 * vd
        v = r01 * vn + r11 * ve + r21 * vd
        w = r02 * vn + r12 * ve + r22 * vd
        roll = math.atan2(r21, r22)
        pitch = math.asin(max(-1.0, min(1.0, -r20)))
        yaw = math.atan2(r10, r00)
        values = np.array((x, y, z, qw, qx, qy, qz, roll, pitch, yaw, vn, ve, vd, u, v, w, p, q, r))
        return StateEstimate(t_tick_s, values[0:3], values[3:7], values[7:10], values[10:13], values[13:16],
                             values[16:19], age, age <= limit)
