"""Motion-capture pose messages (SPEC §9 `mocap/<body>/pose`, `wire.messages.POSE`): their gatekeeper.

`decode_pose` checks one message's own content; `PoseValidator.update(payload, t_receive_s)`
is what the runtime calls per message. It returns a `PoseSample` or None, never raises, and
counts every rejection by reason, so that bad input is reported in status instead of flown.

Rules, in the order they are checked:

- `type`, `size`: not bytes, or not exactly 68 of them;
- `not_finite`: a NaN or Inf anywhere; `range`: a coordinate beyond ±1 km;
- `quaternion`: |‖q‖ − 1| above the tolerance (smaller deviations are normalised away);
- `duplicate`: the frame number or the timestamp of the last accepted pose again;
- `stale`: the timestamp is behind the stream's clock estimate by more than `max_age_s`
  (a recording replayed later, a frame held back);
- `future`: the timestamp is ahead of the stream's clock estimate by more than the tolerance
  (with `mocap.clock: shared`, ahead of its own arrival by more than the clock's
  synchronisation error `shared_clock_error_s`: a spoof stamped ahead cannot pass);
- `out_of_order`: an older frame number or timestamp than the last accepted pose;
- `jump`: the position moved faster than `max_speed_mps` over the source time elapsed
  (plus a margin for noise).

A real relocation (the tracker re-identifies the body elsewhere) or a restarted sender
(frame numbers from 0) would be rejected forever under `out_of_order` and `jump`. So a run
of `resync_frames` consecutive poses rejected for those reasons that agree with each
other — frame numbers and timestamps rising, positions within the speed limit of each
other — re-seats the stream: the last of them is accepted and becomes the new reference
(`resyncs` counts these). A stream interleaved with good poses never re-seats, because
every accepted pose ends the run. `stale` and `future` poses never re-seat it: the
clock is not re-learnt, so a replayed recording cannot take the stream over.

Clocks: the sender's clock is not ours. The per-stream offset (receive time − source
time) is learnt at the first pose and then tracked as a slowly drifting minimum, the
arrival with the least delay: it rises by at most CLOCK_DRIFT of the time elapsed, and
falls no further than `future_tolerance_s` plus that drift below the first pose's
offset, so no sequence of poses walks it away. The pose's measurement time in our clock
is its source time plus that offset minus the configured fixed latency
(`t_measured_s`), which is what the estimator predicts from. A sender whose clock steps
(another host, a clock reset) is rejected as `stale` or `future` until the runtime
restarts. The least delay is part of the learnt offset, so a constant transport delay
is not seen; with `mocap.clock: shared` (the sender stamps with the runtime's clock: SITL,
PTP-synchronised hosts) the offset is 0, the whole delay is seen and the estimator
predicts over it; `stale` and `future` then bound the delay itself.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from estimation.estimator import PoseSample
from wire.messages import POSE

if TYPE_CHECKING:                 # firmware_py.config imports the Zenoh link, which checks poses here
    from firmware_py.config import MocapConfig

MAX_ABS_POSITION_M = 1000.0
"""No arena is larger: a coordinate beyond this is garbage, whatever the rate."""
CLOCK_DRIFT = 1e-4
"""How fast the offset floor may rise per second of receive time (100 ppm of clock drift)."""
LATENCY_WINDOW = 512
"""Recent poses kept for the latency percentiles."""
MAX_AGE_S = 0.5
"""A pose whose source time is this far behind the stream's clock is stale [s]: older than
the failsafe timeout's default, useless to fly on, and what a replayed recording looks like."""

TYPE, SIZE, NOT_FINITE, RANGE, QUATERNION = "type", "size", "not_finite", "range", "quaternion"
DUPLICATE, STALE, FUTURE, OUT_OF_ORDER, JUMP = "duplicate", "stale", "future", "out_of_order", "jump"
REASONS = (TYPE, SIZE, NOT_FINITE, RANGE, QUATERNION, DUPLICATE, STALE, FUTURE, OUT_OF_ORDER, JUMP)
"""Every rejection reason, in the order the checks run."""
_RESYNCABLE = (OUT_OF_ORDER, JUMP)


class PoseRejected(ValueError):
    """A pose message that must not be used; `reason` is one of REASONS."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


def decode_pose(payload, t_receive_s: float = 0.0, quaternion_tolerance: float = 1e-3) -> PoseSample:
    """A checked pose from one message (its own content only: size, finite, range, unit
    quaternion, normalised); raises PoseRejected. t_measured_s is set to t_receive_s."""
    t_ns, frame, x, y, z, qw, qx, qy, qz = _decoded(payload, quaternion_tolerance)
    return PoseSample(t_ns, frame, np.array((x, y, z)), np.array((qw, qx, qy, qz)), t_receive_s, t_receive_s)


def content_reason(payload, quaternion_tolerance: float = 1e-3) -> str | None:
    """The first of `decode_pose`'s checks that `payload` fails (TYPE, SIZE, NOT_FINITE, RANGE,
    QUATERNION), or None: nothing built, nothing raised. The link runs it on every message
    before one may take the pose slot, so a flood of garbage neither displaces a real pose
    nor costs more than an unpack and a few comparisons (about 1 µs)."""
    if not isinstance(payload, _BYTES):
        return TYPE
    if len(payload) != POSE.size:
        return SIZE
    _, _, x, y, z, qw, qx, qy, qz = POSE.unpack(payload)
    # finite·0 is 0 and inf·0 or nan·0 is nan: one test for all seven, and it cannot overflow
    if not math.isfinite(x * 0.0 + y * 0.0 + z * 0.0 + qw * 0.0 + qx * 0.0 + qy * 0.0 + qz * 0.0):
        return NOT_FINITE
    if abs(x) > MAX_ABS_POSITION_M or abs(y) > MAX_ABS_POSITION_M or abs(z) > MAX_ABS_POSITION_M:
        return RANGE
    if abs(math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz) - 1.0) > quaternion_tolerance:
        return QUATERNION
    return None


_BYTES = (bytes, bytearray, memoryview)


def _decoded(payload, quaternion_tolerance: float) -> tuple:
    """`decode_pose`'s checks on plain numbers: (t_ns, frame, x, y, z, qw, qx, qy, qz), the
    quaternion normalised; raises PoseRejected."""
    reason = content_reason(payload, quaternion_tolerance)
    if reason is TYPE:
        raise PoseRejected(TYPE, f"payload is {type(payload).__name__}, not bytes")
    if reason is SIZE:
        raise PoseRejected(SIZE, f"{len(payload)} bytes, not {POSE.size}")
    t_ns, frame, x, y, z, qw, qx, qy, qz = POSE.unpack(payload)
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if reason is not None:
        details = {NOT_FINITE: f"{(x, y, z, qw, qx, qy, qz)}", RANGE: f"position ({x}, {y}, {z}) m",
                   QUATERNION: f"|q| = {norm}"}
        raise PoseRejected(reason, details[reason])
    return t_ns, frame, x, y, z, qw / norm, qx / norm, qy / norm, qz / norm


class _Track:
    """The last pose of a run of rejected poses that agree with each other."""

    __slots__ = ("count", "frame", "t_ns", "x", "y", "z")

    def __init__(self, frame: int, t_ns: int, x: float, y: float, z: float):
        self.count, self.frame, self.t_ns, self.x, self.y, self.z = 1, frame, t_ns, x, y, z


class PoseValidator:
    """Accepts, rejects and counts the poses of one stream (see the module docstring).

    The stream's state is plain numbers (the last accepted pose's frame, time and position):
    a pose is unpacked and judged without building an object, and `update(..., out=)` writes
    an accepted one into the caller's preallocated `PoseSample`."""

    def __init__(self, config: MocapConfig | None = None, max_age_s: float = MAX_AGE_S):
        if not max_age_s > 0:
            raise ValueError(f"max_age_s must be > 0 s, got {max_age_s}")
        if config is None:
            from firmware_py.config import MocapConfig
            config = MocapConfig()
        self.config = config
        self.max_age_s = max_age_s
        self.rejected: dict[str, int] = dict.fromkeys(REASONS, 0)
        """Rejections by reason."""
        self.rejected_total = 0
        """Their sum."""
        self.accepted = 0
        self.dropped_frames = 0
        """Frame numbers skipped between consecutive accepted poses."""
        self.resyncs = 0
        """Times a run of agreeing rejected poses re-seated the stream."""
        self._seated = False
        """A pose has been accepted: the _last_* fields hold it."""
        self._last_pose: tuple = ()
        self._last_frame = self._last_t_ns = 0
        self._last_x = self._last_y = self._last_z = 0.0
        self._track: _Track | None = None
        self._t0_ns = 0
        self._offset_s = 0.0
        self._first_offset_s = 0.0
        self._first_receive_s = 0.0
        self._last_receive_s = 0.0
        self._jitter = np.zeros(LATENCY_WINDOW)
        self._delay = np.zeros(LATENCY_WINDOW)
        self._count = 0
        self._shared = self.config.clock == "shared"
        """The sender's clock is ours: the offset stays 0."""

    @property
    def last(self) -> PoseSample | None:
        """The last accepted pose (None before the first)."""
        if not self._seated:
            return None
        (t_ns, frame, x, y, z, qw, qx, qy, qz, t_receive_s), measured, reseated = self._last_pose
        return PoseSample(t_ns, frame, np.array((x, y, z)), np.array((qw, qx, qy, qz)), t_receive_s,
                          measured, reseated)

    def _reject(self, reason: str) -> None:
        self.rejected[reason] += 1
        self.rejected_total += 1

    def update(self, payload, t_receive_s: float, out: PoseSample | None = None) -> PoseSample | None:
        """The pose if it passes every rule, else None (and the reason counted). With `out`
        the accepted pose is written into it (and it is returned); a rejected one leaves it
        as it was."""
        try:
            t_ns, frame, x, y, z, qw, qx, qy, qz = _decoded(payload, self.config.quaternion_tolerance)
        except PoseRejected as exc:
            self._reject(exc.reason)
            return None
        pose = (t_ns, frame, x, y, z, qw, qx, qy, qz, t_receive_s)
        if not self._seated:
            reason = self._clock_reason(t_ns, t_receive_s) if self._shared else None
            if reason is not None:              # a shared clock judges the first pose too
                self._reject(reason)
                return None
            self._first_receive_s = t_receive_s
            if not self._shared:
                self._t0_ns, self._first_offset_s = t_ns, t_receive_s
                self._offset_s = t_receive_s
            return self._accept(pose, True, out)
        reason = self._reason(t_ns, frame, x, y, z, t_receive_s)
        if reason is None:
            self._track = None
            return self._accept(pose, False, out)
        self._reject(reason)
        if reason in _RESYNCABLE and self._extend_track(frame, t_ns, x, y, z):
            self.rejected[reason] -= 1          # the run's last pose is accepted after all
            self.rejected_total -= 1
            self.resyncs += 1
            self._track = None
            return self._accept(pose, True, out)
        return None

    def _reason(self, t_ns: int, frame: int, x: float, y: float, z: float, t_receive_s: float) -> str | None:
        last_frame, last_t_ns = self._last_frame, self._last_t_ns
        if frame == last_frame or t_ns == last_t_ns:
            return DUPLICATE
        clock = self._clock_reason(t_ns, t_receive_s)
        if clock is not None:
            return clock
        if frame < last_frame or t_ns < last_t_ns:
            return OUT_OF_ORDER
        if not self._plausible(self._last_x, self._last_y, self._last_z, x, y, z, t_ns - last_t_ns):
            return JUMP
        return None

    def _clock_reason(self, t_ns: int, t_receive_s: float) -> str | None:
        """STALE or FUTURE against the stream's clock estimate, or None."""
        offset = t_receive_s - (t_ns - self._t0_ns) * 1e-9
        if offset > self._offset_s + self.max_age_s:
            return STALE
        if self._shared:              # nothing arrives before it was measured, on one clock
            return FUTURE if offset < -self.config.shared_clock_error_s else None
        drift = CLOCK_DRIFT * max(t_receive_s - self._first_receive_s, 0.0)
        if offset < max(self._offset_s, self._first_offset_s - drift) - self.config.future_tolerance_s:
            return FUTURE
        return None

    def _plausible(self, ax: float, ay: float, az: float, bx: float, by: float, bz: float,
                   dt_ns: int) -> bool:
        cfg = self.config
        dt = max(dt_ns * 1e-9, 0.5 / cfg.rate_hz)
        dx, dy, dz = bx - ax, by - ay, bz - az
        return math.sqrt(dx * dx + dy * dy + dz * dz) <= cfg.max_speed_mps * dt + cfg.jump_margin_m

    def _extend_track(self, frame: int, t_ns: int, x: float, y: float, z: float) -> bool:
        """Add a rejected pose to the run; True when the run is long enough to re-seat."""
        track = self._track
        if (track is not None and frame > track.frame and t_ns > track.t_ns
                and self._plausible(track.x, track.y, track.z, x, y, z, t_ns - track.t_ns)):
            track.count += 1
            track.frame, track.t_ns, track.x, track.y, track.z = frame, t_ns, x, y, z
        else:
            self._track = track = _Track(frame, t_ns, x, y, z)
        return track.count >= self.config.resync_frames

    def _accept(self, pose: tuple, reseat: bool, out: PoseSample | None) -> PoseSample:
        t_ns, frame, x, y, z, qw, qx, qy, qz, t_receive_s = pose
        seated = self._seated
        if not reseat:
            self.dropped_frames += frame - self._last_frame - 1
        t0 = self._t0_ns
        if seated and not self._shared:  # the clock passed the checks: track its least delay
            risen = self._offset_s + CLOCK_DRIFT * max(t_receive_s - self._last_receive_s, 0.0)
            self._offset_s = min(risen, t_receive_s - (t_ns - t0) * 1e-9)
        self._last_receive_s = t_receive_s
        offset = t_receive_s - (t_ns - t0) * 1e-9
        slot = self._count % LATENCY_WINDOW
        self._jitter[slot] = offset - self._offset_s
        self._delay[slot] = t_receive_s - t_ns * 1e-9
        self._count += 1
        self.accepted += 1
        measured = t_receive_s - (offset - self._offset_s) - self.config.latency_s
        self._seated = True
        self._last_frame, self._last_t_ns = frame, t_ns
        self._last_x, self._last_y, self._last_z = x, y, z
        reseated = reseat and seated
        self._last_pose = (pose, measured, reseated)
        if out is None:
            return PoseSample(t_ns, frame, np.array((x, y, z)), np.array((qw, qx, qy, qz)), t_receive_s,
                              measured, reseated)
        out.t_source_ns, out.frame, out.t_receive_s, out.t_measured_s, out.reseated = (
            t_ns, frame, t_receive_s, measured, reseated)
        out.position[:] = (x, y, z)
        out.quaternion[:] = (qw, qx, qy, qz)
        return out

    def latency(self) -> dict[str, float]:
        """Over the recent poses: `jitter_*` is the delay beyond the stream's least delay (the
        clock offset cancels); `delay_*` is receive − source time, meaningful only when both
        clocks are one (SITL on one machine, PTP-synchronised hosts)."""
        n = min(self._count, LATENCY_WINDOW)
        if n == 0:
            return {}
        jitter, delay = self._jitter[:n], self._delay[:n]
        j50, j99 = np.percentile(jitter, (50, 99))
        d50, d99 = np.percentile(delay, (50, 99))
        return {"jitter_p50_s": float(j50), "jitter_p99_s": float(j99), "jitter_max_s": float(jitter.max()),
                "delay_p50_s": float(d50), "delay_p99_s": float(d99)}

    def report(self) -> dict:
        """Plain data for status and logs."""
        return {"accepted": self.accepted, "rejected": dict(self.rejected),
                "rejected_total": self.rejected_total, "dropped_frames": self.dropped_frames,
                "resyncs": self.resyncs, "latency": self.latency()}
