"""Body velocities and rates from motion-capture poses (the build without an IMU).

Two small Kalman filters, each the same three-state model per axis, (value, rate,
acceleration), with the acceleration decaying at time constant τ (Singer 1970,
"Estimating optimal tracking filter performance for manned maneuvering targets",
IEEE Trans. AES-6(4)) and white jerk as process noise:

- position: x, y, z in the world frame → world velocity → body (u, v, w) by the attitude;
- attitude: a multiplicative filter: a nominal quaternion q̂, and per body axis the
  error angle (folded into q̂ at every correction), the body rate and its derivative.
  The pose's attitude enters as the rotation vector of q̂* ⊗ q_measured.

What carries the state between poses is `EstimatorConfig.prediction`:

- "pose": the Singer model alone, the acceleration states hold the whole (angular)
  acceleration, which the filter must infer from the poses (what training models);
- "vehicle": the vehicle model (`sim.dynamics`, `estimation.model_prediction`) driven by
  the motor commands the runtime sent (`command_sent`), so the torques and thrust are
  known; the acceleration states then hold only what the model misses (a weak motor, a
  gust, model error), with their own process noise (`model_*`). The input does not change
  the covariance, so both modes share the same covariance arithmetic.

The three axes of a filter share one model, one measurement noise and one dt, so they
share one covariance: a gain is computed once per pose for all three. Poses enter at
their own measurement time (`PoseSample.t_measured_s`), so irregular arrivals and lost
frames only change dt. `update(sample, t_tick_s)` then predicts from the last pose to
the tick (latency compensation; with no new pose, flying on the prediction). Beyond
`max_predict_s` the prediction is held and the estimate is not valid.

Innovation gates: a pose farther from the prediction than `gate_sigmas` times the
innovation's standard deviation, and than `gate_position_m` / `gate_attitude_rad`, is
rejected and counted (`gated_position`, `gated_attitude`): a spoofed or swapped frame
never enters the filter. Only `reseat_frames` rejected poses in a row that agree with
each other (their innovations within the gate of one another: one offset, the motion
continuing) restart the filters at the last of them (`reinits`), as does a pose the
validator re-seated the stream on (`PoseSample.reseated`, itself the end of such a run).
The gate's deviation grows while no pose is taken, so a stream that returns after a
dropout is taken again.

Plain floats, no per-tick numpy work but filling the estimate's one array (a preallocated
one with `predict(..., out=)`, as the runtime's loop does): this runs every tick of a
Raspberry Pi's control loop.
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
    gate_sigmas: float = param(8.0, **POSITIVE,
                               doc="a pose farther from the prediction than this many standard deviations "
                                   "of the innovation (and than the gate_* distances) is rejected")
    gate_position_m: float = param(0.02, **POSITIVE, unit="m",
                                   doc="a position innovation within this distance always passes the gate")
    gate_attitude_rad: float = param(0.05, **POSITIVE, unit="rad",
                                     doc="an attitude innovation within this angle always passes the gate")
    reseat_frames: int = param(5, low=2, doc="rejected poses in a row that agree with each other restart "
                                             "the filters at the last of them")
    prediction: str = param("pose", choices=("pose", "vehicle"),
                            doc="between poses: 'pose' (the poses alone) or 'vehicle' (the vehicle model "
                                "driven by the commands sent)")
    model_position_jerk_psd: float = param(0.1, **POSITIVE, unit="m²/s⁵",
                                           doc="vehicle prediction: spectral density of the jerk of what "
                                               "the model misses")
    model_attitude_jerk_psd: float = param(2.0, **POSITIVE, unit="rad²/s⁵",
                                           doc="vehicle prediction: the same for the angular acceleration")
    model_accel_tau_s: float = param(0.5, **POSITIVE, unit="s",
                                     doc="vehicle prediction: what the model misses decays with this "
                                         "time constant")
    model_step_s: float = param(0.02, **POSITIVE, unit="s",
                                doc="vehicle prediction: the longest integration step of the model")


@dataclass(slots=True)
class PoseSample:
    """One accepted motion-capture pose (`firmware_py.pose.PoseValidator` may refill one in
    place rather than build a new one per frame)."""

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
            self.t_measured_s = self.t_receive_s


MAX_AHEAD = 64
"""Predictions past the last pose kept to continue from (the vehicle prediction)."""
INITIAL_RATE_SIGMA = 2.0
"""Prior standard deviation of a (angular) velocity before the second pose [m/s, rad/s]."""
INITIAL_ACCEL_SIGMA = 10.0
"""Prior standard deviation of a (angular) acceleration [m/s², rad/s²]."""


@dataclass(slots=True)
class StateEstimate:
    """The vehicle's state at one tick, predicted from the poses received until then.

    Its arrays are views of one (19,) array, `values`, in the order of COLUMNS, so a
    preallocated estimate (`empty()`) can be filled in place each tick (`PoseEstimator.predict`
    with `out=`) and copied into a log row at once."""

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
    values: np.ndarray | None = None
    """The array the six arrays above view (position … rates, 19 values); None when they
    were given apart."""

    COLUMNS = ("est_x", "est_y", "est_z", "est_qw", "est_qx", "est_qy", "est_qz", "est_phi", "est_theta",
               "est_psi", "est_vn", "est_ve", "est_vd", "est_u", "est_v", "est_w", "est_p", "est_q", "est_r",
               "est_age_s", "est_valid")
    """Log column names of `row()`."""

    @classmethod
    def empty(cls) -> StateEstimate:
        """An estimate of NaNs at t = 0, its arrays views of one preallocated `values`."""
        values = np.full(19, math.nan)
        return cls(0.0, values[0:3], values[3:7], values[7:10], values[10:13], values[13:16],
                   values[16:19], math.inf, False, values)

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

    def predicted(self, dt: float) -> tuple[float, ...]:
        """F P Fᵀ + Q over dt, P itself unchanged."""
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
        return (a00 + dt * a01 + f02 * a02 + q * dt3 * dt2 / 20.0,
                a01 + f12 * a02 + q * dt2 * dt2 / 8.0,
                e * a02 + q * dt3 / 6.0,
                a11 + f12 * a12 + q * dt3 / 3.0,
                e * a12 + q * dt2 / 2.0,
                e * e * p22 + q * dt)

    def predict(self, dt: float) -> None:
        """P ← F P Fᵀ + Q over dt."""
        self.p = self.predicted(dt)

    def innovation_variance(self) -> float:
        """Per axis, of a measurement of the value against the current P."""
        return self.p[0] + self.r

    def correct(self) -> tuple[float, float, float]:
        """The gain K for a measurement of the value; P ← (I − K H) P."""
        p00, p01, p02, p11, p12, p22 = self.p
        s = p00 + self.r
        k0, k1, k2 = p00 / s, p01 / s, p02 / s
        self.p = (p00 - k0 * p00, p01 - k0 * p01, p02 - k0 * p02, p11 - k1 * p01, p12 - k1 * p02,
                  p22 - k2 * p02)
        return k0, k1, k2


class Motion:
    """The estimator's state at one time: position, world velocity, acceleration, attitude,
    body rates, angular acceleration (the acceleration states: all of it, or with the vehicle
    prediction what the model misses), and the model's motor states (motor lag) if any."""

    __slots__ = ("t", "pos", "vel", "acc", "quat", "rate", "ang_acc", "motors")

    def __init__(self, t, pos, vel, acc, quat, rate, ang_acc, motors=()):
        self.t, self.pos, self.vel, self.acc = t, pos, vel, acc
        self.quat, self.rate, self.ang_acc, self.motors = quat, rate, ang_acc, motors


def _rotation(q):
    """R(q) as nine floats, as sim.rotations.rotation_entries."""
    qw, qx, qy, qz = q
    ww, xx, yy, zz = qw * qw, qx * qx, qy * qy, qz * qz
    wx, wy, wz, xy, xz, yz = qw * qx, qw * qy, qw * qz, qx * qy, qx * qz, qy * qz
    return (ww + xx - yy - zz, 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), ww - xx + yy - zz, 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), ww - xx - yy + zz)


def _to_body(r, v):
    """Rᵀ v."""
    return [r[0] * v[0] + r[3] * v[1] + r[6] * v[2], r[1] * v[0] + r[4] * v[1] + r[7] * v[2],
            r[2] * v[0] + r[5] * v[1] + r[8] * v[2]]


def _to_world(r, v):
    """R v."""
    return [r[0] * v[0] + r[1] * v[1] + r[2] * v[2], r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
            r[6] * v[0] + r[7] * v[1] + r[8] * v[2]]


class PoseEstimator:
    """Position, attitude, their rates and accelerations from poses; `update` once a tick,
    and with the vehicle prediction `command_sent` after each command."""

    def __init__(self, config: EstimatorConfig | None = None, vehicle=None):
        self.config = c = config or EstimatorConfig()
        self.model = None
        if c.prediction == "vehicle":
            if vehicle is None:
                raise ValueError("estimator.prediction 'vehicle' needs the vehicle: "
                                 "PoseEstimator(config, vehicle)")
            from estimation.model_prediction import ModelPrediction

            self.model = ModelPrediction(vehicle, c.model_step_s)
            position = (c.model_position_jerk_psd, c.model_accel_tau_s)
            attitude = (c.model_attitude_jerk_psd, c.model_accel_tau_s)
        elif c.prediction == "pose":
            position = (c.position_jerk_psd, c.position_accel_tau_s)
            attitude = (c.attitude_jerk_psd, c.attitude_accel_tau_s)
        else:
            raise ValueError(f"estimator.prediction {c.prediction!r}: must be 'pose' or 'vehicle'")
        self.position_model = AxisModel(c.position_sigma_m, *position)
        self.attitude_model = AxisModel(c.attitude_sigma_rad, *attitude)
        self.reset()

    def reset(self) -> None:
        """Forget everything (before the first pose the estimate is not valid)."""
        self.state: Motion | None = None
        self._ahead: list[Motion] = []
        """Predictions past the state, oldest first (the vehicle model continues from them)."""
        self.position_model.reset()
        self.attitude_model.reset()
        if self.model is not None:
            self.model.reset()
        self._track: tuple[int, list[float], tuple[float, float, float]] | None = None
        self.poses = 0
        self.stale = 0
        """Poses ignored because they were not newer than the last one."""
        self.gated_position = 0
        """Poses rejected because their position was inconsistent with the prediction."""
        self.gated_attitude = 0
        """Poses rejected because their attitude was (and the position was not)."""
        self.reinits = 0
        """Filters restarted: on a re-seated stream, or a run of agreeing rejected poses."""

    @property
    def t_last_s(self) -> float | None:
        """Measurement time of the last pose taken (None before the first)."""
        return None if self.state is None else self.state.t

    def model_residual(self) -> tuple[float, float, float] | None:
        """The angular acceleration [rad/s², body] the vehicle model missed at the last pose (what
        the filter superposes on it: a weak motor's torque, an offset centre of mass, over the
        inertia); None with the pose-only prediction or before a pose."""
        if self.model is None or self.state is None:
            return None
        bx, by, bz = self.state.ang_acc
        return (bx, by, bz)

    def command_sent(self, t_s: float, command) -> None:
        """The motor command (four floats, the actuator's unit) sent at t_s; the vehicle
        prediction integrates through it, the pose prediction ignores it."""
        if self.model is not None:
            self.model.sent(t_s, command)

    def report(self) -> dict:
        """Counters, plain data for status and logs."""
        return {"poses": self.poses, "stale": self.stale, "gated_position": self.gated_position,
                "gated_attitude": self.gated_attitude, "reinits": self.reinits,
                "prediction": self.config.prediction}

    # --- motion between poses ------------------------------------------------------------------

    def _propagate(self, m: Motion, t: float) -> Motion:
        """m carried to t ≥ m.t without a measurement."""
        h = t - m.t
        if self.model is None:
            c = self.config
            pf02, pf12, pe = singer_transition(h, c.position_accel_tau_s)
            af02, af12, ae = singer_transition(h, c.attitude_accel_tau_s)
            (x, y, z), (vn, ve, vd), (ax, ay, az) = m.pos, m.vel, m.acc
            (p, q, r), (bx, by, bz) = m.rate, m.ang_acc
            quat = _normalised(_mul(m.quat, _exp(h * p + af02 * bx, h * q + af02 * by, h * r + af02 * bz)))
            return Motion(t, [x + h * vn + pf02 * ax, y + h * ve + pf02 * ay, z + h * vd + pf02 * az],
                          [vn + pf12 * ax, ve + pf12 * ay, vd + pf12 * az], [pe * ax, pe * ay, pe * az],
                          quat, [p + af12 * bx, q + af12 * by, r + af12 * bz], [ae * bx, ae * by, ae * bz])
        # the vehicle model, and on top of it what it misses (Singer, superposed)
        x = [*m.pos, *_to_body(_rotation(m.quat), m.vel), *m.quat, *m.rate, *m.motors]
        x = self.model.integrate(x, m.t, t)
        f02, f12, e = singer_transition(h, self.config.model_accel_tau_s)
        (ax, ay, az), (bx, by, bz) = m.acc, m.ang_acc
        quat = (x[6], x[7], x[8], x[9])
        if bx != 0.0 or by != 0.0 or bz != 0.0:
            quat = _normalised(_mul(quat, _exp(f02 * bx, f02 * by, f02 * bz)))
        vel = _to_world(_rotation((x[6], x[7], x[8], x[9])), x[3:6])
        return Motion(t, [x[0] + f02 * ax, x[1] + f02 * ay, x[2] + f02 * az],
                      [vel[0] + f12 * ax, vel[1] + f12 * ay, vel[2] + f12 * az], [e * ax, e * ay, e * az],
                      quat, [x[10] + f12 * bx, x[11] + f12 * by, x[12] + f12 * bz],
                      [e * bx, e * by, e * bz], x[13:])

    def _carried(self, t: float) -> Motion:
        """The state carried to t ≥ its time. The vehicle model continues from a prediction
        at or before t made from this state where a command began: the model's steps are
        those of an integration from the state itself (split there anyway), not repeated, and
        the superposed acceleration states compose (exactly for the position)."""
        last = self.state
        if self.model is None:
            return self._propagate(last, t)
        if t == last.t:
            return last
        start, ahead = last, self._ahead
        for m in reversed(ahead):
            if m.t == t:
                return m
            if m.t < t and self.model.changes_at(m.t):
                start = m
                break
        m = self._propagate(start, t)
        if len(ahead) >= MAX_AHEAD:
            del ahead[0]
        ahead.append(m)
        return m

    def _seat(self, t: float, position: list[float], quaternion, vel=(0.0, 0.0, 0.0),
              rate=(0.0, 0.0, 0.0)) -> None:
        """Begin (again) at a pose: the given motion, no acceleration, the prior covariances."""
        motors = ()
        if self.model is not None and self.model.motor_lag:
            motors = list(self.model.in_force(t))
        self.state = Motion(t, position, list(vel), [0.0, 0.0, 0.0], quaternion, list(rate),
                            [0.0, 0.0, 0.0], motors)
        self._ahead = []
        self._track = None
        self.position_model.reset()
        self.attitude_model.reset()
        if self.model is not None:
            self.model.forget_before(t)

    # --- corrections ---------------------------------------------------------------------------

    def correct(self, sample: PoseSample) -> None:
        """Take one pose at its measurement time (or reject it at the gate)."""
        t = sample.t_measured_s
        measured_pos = sample.position.tolist()
        measured_quat = tuple(sample.quaternion.tolist())
        if self.state is None:
            self._seat(t, measured_pos, measured_quat)
            self.poses += 1
            return
        last = self.state
        dt = t - last.t
        if not dt > 0.0:
            self.stale += 1
            return
        limit = self.config.max_predict_s
        prior = self._carried(t if self.model is None or dt <= limit else last.t + limit)
        if sample.reseated:
            self._restart(t, measured_pos, measured_quat, prior)
            return
        p_pos, p_att = self.position_model.predicted(dt), self.attitude_model.predicted(dt)
        (x, y, z), (mx, my, mz) = prior.pos, measured_pos
        ex, ey, ez = mx - x, my - y, mz - z
        e_att = _log_of_difference(prior.quat, measured_quat)
        c = self.config
        gate_pos = max(c.gate_sigmas ** 2 * (p_pos[0] + self.position_model.r), c.gate_position_m ** 2)
        gate_att = max(c.gate_sigmas ** 2 * (p_att[0] + self.attitude_model.r), c.gate_attitude_rad ** 2)
        pos_out = ex * ex + ey * ey + ez * ez > gate_pos
        if pos_out or e_att[0] ** 2 + e_att[1] ** 2 + e_att[2] ** 2 > gate_att:
            if pos_out:
                self.gated_position += 1
            else:
                self.gated_attitude += 1
            if self._extend_track([ex, ey, ez], e_att, gate_pos, gate_att):
                if pos_out:                      # the run's last pose is taken after all
                    self.gated_position -= 1
                else:
                    self.gated_attitude -= 1
                self._restart(t, measured_pos, measured_quat, prior)
            return
        self._track = None
        self.poses += 1
        self.position_model.p, self.attitude_model.p = p_pos, p_att
        k0, k1, k2 = self.position_model.correct()
        (x, y, z), (vx, vy, vz), (ax, ay, az) = prior.pos, prior.vel, prior.acc
        prior.pos = [x + k0 * ex, y + k0 * ey, z + k0 * ez]
        prior.vel = [vx + k1 * ex, vy + k1 * ey, vz + k1 * ez]
        prior.acc = [ax + k2 * ex, ay + k2 * ey, az + k2 * ez]
        k0, k1, k2 = self.attitude_model.correct()
        ex, ey, ez = e_att
        (p, q, r), (bx, by, bz) = prior.rate, prior.ang_acc
        prior.quat = _normalised(_mul(prior.quat, _exp(k0 * ex, k0 * ey, k0 * ez)))
        prior.rate = [p + k1 * ex, q + k1 * ey, r + k1 * ez]
        prior.ang_acc = [bx + k2 * ex, by + k2 * ey, bz + k2 * ez]
        prior.t = t
        self.state, self._ahead = prior, []
        if self.model is not None:
            self.model.forget_before(t)

    def _extend_track(self, e_pos: list[float], e_att, gate_pos: float, gate_att: float) -> bool:
        """Add a rejected pose's innovations to the run; True when the run is long enough to
        re-seat. Poses agree when their innovations lie within the gate of each other."""
        track = self._track
        if track is not None:
            count, p0, a0 = track
            dp = (e_pos[0] - p0[0]) ** 2 + (e_pos[1] - p0[1]) ** 2 + (e_pos[2] - p0[2]) ** 2
            da = (e_att[0] - a0[0]) ** 2 + (e_att[1] - a0[1]) ** 2 + (e_att[2] - a0[2]) ** 2
            count = count + 1 if dp <= gate_pos and da <= gate_att else 1
        else:
            count = 1
        self._track = (count, e_pos, e_att)
        return count >= self.config.reseat_frames

    def _restart(self, t: float, position: list[float], quaternion, prior: Motion) -> None:
        """Both filters begin again at a pose (the stream was re-seated on it): velocity and
        rates kept from the prediction (the body did not change its motion, the stream its
        reference)."""
        self._seat(t, position, quaternion, prior.vel, prior.rate)
        self.poses += 1
        self.reinits += 1

    # --- the tick ----------------------------------------------------------------------------

    def update(self, sample: PoseSample | None, t_tick_s: float,
               out: StateEstimate | None = None) -> StateEstimate:
        """Take this tick's new pose (None: none arrived) and predict to the tick time (into
        `out` when given, see `predict`)."""
        if sample is not None:
            self.correct(sample)
        return self.predict(t_tick_s, out)

    def predict(self, t_tick_s: float, out: StateEstimate | None = None) -> StateEstimate:
        """The state at t_tick_s from the last pose, the filters unchanged: a new estimate, or
        `out` (one of `StateEstimate.empty()`) filled in place and returned, so that a loop
        allocates nothing a tick (what it keeps of `out` changes at its next use)."""
        if out is None:
            out = StateEstimate.empty()
        last = self.state
        out.t_s = t_tick_s
        if last is None:
            out.values.fill(math.nan)
            out.age_s, out.valid = math.inf, False
            return out
        age = t_tick_s - last.t
        limit = self.config.max_predict_s
        h = limit if age > limit else (age if age > 0.0 else 0.0)
        m = self._carried(last.t + h)
        quat = m.quat
        qw, qx, qy, qz = quat
        vel = m.vel
        r = _rotation(quat)
        u, v, w = _to_body(r, vel)
        (x, y, z), (p, q, rr) = m.pos, m.rate
        out.values[:] = (x, y, z, qw, qx, qy, qz, math.atan2(r[7], r[8]),
                         math.asin(max(-1.0, min(1.0, -r[6]))), math.atan2(r[3], r[0]),
                         vel[0], vel[1], vel[2], u, v, w, p, q, rr)
        out.age_s, out.valid = age, age <= limit
        return out
