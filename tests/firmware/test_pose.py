"""Pose messages (firmware_py.pose): the SPEC §9 wire format bit for bit, and the validator's rules."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest

from firmware_py.config import MocapConfig
from firmware_py.pose import (
    REASONS,
    PoseRejected,
    PoseValidator,
    decode_pose,
)
from wire.messages import POSE, encode_pose

LEVEL = (1.0, 0.0, 0.0, 0.0)
PERIOD_NS = 10_000_000                      # 100 Hz


def le_uint(value: int, size: int) -> bytes:
    return value.to_bytes(size, "little")


def le_double(value: float) -> bytes:
    return np.array([value], dtype="<f8").tobytes()


def pose(k: int, position=(0.0, 0.0, -1.0), quaternion=LEVEL, t0_ns: int = 5_000_000_000) -> bytes:
    """Frame k of a 100 Hz stream."""
    return encode_pose(t0_ns + k * PERIOD_NS, k, position, quaternion)


def test_encode_writes_the_spec_layout_bit_for_bit():
    payload = encode_pose(1_700_000_000_123_456_789, 4_000_000_000, (1.5, -2.25, -0.75),
                          (0.5, 0.5, -0.5, 0.5))
    expected = (le_uint(1_700_000_000_123_456_789, 8) + le_uint(4_000_000_000, 4)
                + b"".join(le_double(v) for v in (1.5, -2.25, -0.75, 0.5, 0.5, -0.5, 0.5)))
    assert payload == expected and len(payload) == POSE.size == 68


def test_decode_reads_back_what_was_encoded_and_normalises_a_slightly_long_quaternion():
    q = np.array([1.0, 2e-4, 0.0, 0.0]) * (1 + 4e-4)
    sample = decode_pose(encode_pose(42, 7, (0.1, 0.2, -0.3), q), t_receive_s=3.5)
    assert (sample.t_source_ns, sample.frame, sample.t_receive_s, sample.t_measured_s) == (42, 7, 3.5, 3.5)
    np.testing.assert_array_equal(sample.position, [0.1, 0.2, -0.3])
    assert np.linalg.norm(sample.quaternion) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(sample.quaternion, q / np.linalg.norm(q), atol=1e-15)


def test_a_sample_without_a_measurement_time_was_measured_when_it_arrived():
    from estimation.estimator import PoseSample

    sample = PoseSample(1, 2, np.zeros(3), np.array(LEVEL), 4.5)
    assert sample.t_measured_s == 4.5


@pytest.mark.parametrize("t_ns, frame", [(-1, 0), (2**64, 0), (0, -1), (0, 2**32)])
def test_encode_refuses_a_timestamp_or_frame_that_does_not_fit_its_field(t_ns, frame):
    with pytest.raises(ValueError, match=str(t_ns if t_ns in (-1, 2**64) else frame)):
        encode_pose(t_ns, frame, (0, 0, 0), LEVEL)


def raw(*values) -> bytes:
    return struct.pack("<QI7d", *values)


@pytest.mark.parametrize("payload, reason", [
    (b"", "size"), (pose(1)[:-1], "size"), (pose(1) + b"\0", "size"), (bytes(136), "size"),
    (raw(1, 1, math.nan, 0, 0, 1, 0, 0, 0), "not_finite"),
    (raw(1, 1, 0, 0, 0, 1, math.inf, 0, 0), "not_finite"),
    (raw(1, 1, 0, -math.inf, 0, 1, 0, 0, 0), "not_finite"),
    (raw(1, 1, 0, 0, 0, math.nan, 0, 0, 0), "not_finite"),
    (raw(1, 1, 0, 0, 1e6, 1, 0, 0, 0), "range"),
    (raw(1, 1, 0, 0, 0, 0, 0, 0, 0), "quaternion"), (raw(1, 1, 0, 0, 0, 1.01, 0, 0, 0), "quaternion"),
    (raw(1, 1, 0, 0, 0, 0.7, 0.7, 0.0, 0.0), "quaternion"),
])
def test_decode_rejects_a_malformed_message_with_its_reason(payload, reason):
    with pytest.raises(PoseRejected) as info:
        decode_pose(payload)
    assert info.value.reason == reason


def test_a_clean_stream_is_accepted_whole_and_gaps_in_frame_numbers_count_as_dropped():
    validator = PoseValidator()
    frames = [k for k in range(100) if k % 10 != 3]           # every tenth frame lost
    for k in frames:
        sample = validator.update(pose(k, position=(0.001 * k, 0, -1)), 0.01 * k + 0.002)
        assert sample is not None and not sample.reseated
    assert validator.accepted == len(frames) and validator.rejected_total == 0
    assert validator.dropped_frames == 10 and validator.last.frame == 99


def feed(validator: PoseValidator, messages) -> list:
    return [validator.update(m, t) for m, t in messages]


def test_duplicates_and_older_frames_are_rejected_and_counted_without_disturbing_the_stream():
    validator = PoseValidator()
    out = feed(validator, [(pose(1), 0.01), (pose(2), 0.02), (pose(2), 0.021), (pose(1), 0.022),
                           (encode_pose(5_000_000_000 + 2 * PERIOD_NS, 3, (0, 0, -1), LEVEL), 0.023),
                           (encode_pose(5_000_000_000 + 1 * PERIOD_NS, 4, (0, 0, -1), LEVEL), 0.024),
                           (pose(3), 0.03)])
    assert [o is not None for o in out] == [True, True, False, False, False, False, True]
    assert validator.rejected["duplicate"] == 2 and validator.rejected["out_of_order"] == 2
    assert validator.dropped_frames == 0 and validator.accepted == 3


def test_a_position_faster_than_the_speed_limit_is_an_impossible_jump():
    validator = PoseValidator(MocapConfig(max_speed_mps=10.0, jump_margin_m=0.02))
    assert validator.update(pose(1, (0, 0, -1)), 0.01) is not None
    assert validator.update(pose(2, (0.11, 0, -1)), 0.02) is not None     # 10 m/s · 10 ms + margin
    assert validator.update(pose(3, (0.30, 0, -1)), 0.03) is None         # 19 m/s
    assert validator.rejected["jump"] == 1
    assert validator.update(pose(13, (1.0, 0, -1)), 0.13) is not None     # 0.7 m in 0.1 s: 7 m/s


def test_a_relocation_is_accepted_after_resync_frames_consecutive_agreeing_poses():
    validator = PoseValidator(MocapConfig(resync_frames=5))
    for k in range(10):
        validator.update(pose(k, (0, 0, -1)), 0.01 * k)
    out = feed(validator, [(pose(k, (2.0, 0, -1)), 0.01 * k) for k in range(10, 16)])
    assert [o is not None for o in out] == [False, False, False, False, True, True]
    assert validator.rejected["jump"] == 4 and validator.resyncs == 1
    np.testing.assert_array_equal(validator.last.position, [2.0, 0, -1])
    assert out[4].reseated and not out[5].reseated


def test_jumps_interleaved_with_good_poses_never_re_seat_the_stream():
    validator = PoseValidator(MocapConfig(resync_frames=3))
    for k in range(0, 60, 2):
        validator.update(pose(k, (0, 0, -1)), 0.01 * k)
        validator.update(pose(k + 1, (2.0, 0, -1)), 0.01 * k + 0.01)
    assert validator.resyncs == 0 and validator.rejected["jump"] == 30 and validator.accepted == 30


def test_a_restarted_sender_whose_frame_numbers_begin_again_is_re_seated():
    validator = PoseValidator(MocapConfig(resync_frames=4))
    for k in range(1000, 1010):
        validator.update(pose(k), 0.01 * k)
    restarted = 5_000_000_000 + 1020 * PERIOD_NS              # the same clock, 0.1 s later
    out = feed(validator, [(pose(k, t0_ns=restarted), 10.2 + 0.01 * k) for k in range(6)])
    assert [o is not None for o in out] == [False, False, False, True, True, True]
    assert validator.rejected["out_of_order"] == 3 and validator.resyncs == 1


def test_a_sender_whose_clock_stepped_is_rejected_and_never_re_seats_the_stream():
    validator = PoseValidator(MocapConfig(resync_frames=4))
    for k in range(1000, 1010):
        validator.update(pose(k), 0.01 * k)
    stepped = 5_200_000_000 + 10_000 * PERIOD_NS               # 90 s ahead
    out = feed(validator, [(pose(k, t0_ns=stepped), 10.2 + 0.01 * k) for k in range(50)])
    assert not any(out) and validator.rejected["future"] == 50 and validator.resyncs == 0


def test_a_recording_replayed_30_s_later_is_rejected_as_stale_and_never_takes_over():
    validator = PoseValidator(MocapConfig(resync_frames=5))
    recording = [pose(k, (0.001 * k, 0, -1)) for k in range(3000)]
    accepted = 0
    for k in range(6000):                                      # 60 s of the live stream at 100 Hz
        live = validator.update(pose(k, (0.001 * k, 0, -1)), 0.01 * k)
        accepted += live is not None
        if k >= 3000:                                          # the first 30 s again, beside it
            assert validator.update(recording[k - 3000], 0.01 * k + 0.002) is None
    assert accepted == 6000 and validator.rejected["stale"] == 3000 and validator.resyncs == 0


def test_a_replay_alone_after_the_live_stream_stopped_is_never_accepted():
    validator = PoseValidator(MocapConfig(resync_frames=5))
    feed(validator, [(pose(k), 0.01 * k) for k in range(100)])
    out = feed(validator, [(pose(k), 31.0 + 0.01 * k) for k in range(99)])      # 30 s later
    assert not any(out) and validator.rejected["stale"] == 99 and validator.accepted == 100


def test_a_frame_older_than_max_age_is_stale_also_in_order():
    validator = PoseValidator(max_age_s=0.5)
    feed(validator, [(pose(k), 0.01 * k) for k in range(10)])
    assert validator.update(pose(10), 0.10 + 0.6) is None and validator.rejected["stale"] == 1
    assert validator.update(pose(11), 0.11 + 0.4) is not None                   # late, not too late
    with pytest.raises(ValueError, match="max_age_s"):
        PoseValidator(max_age_s=0.0)


def test_frames_a_little_ahead_cannot_walk_the_clock_forward():
    validator = PoseValidator(MocapConfig(future_tolerance_s=0.5))
    feed(validator, [(pose(k), 0.01 * k) for k in range(10)])
    ahead = [validator.update(pose(k + 40 * (k - 9)), 0.01 * k) for k in range(10, 20)]  # +0.4 s a frame
    assert ahead[0] is not None                                # 0.4 s ahead: within the tolerance
    assert not any(ahead[1:]) and validator.rejected["future"] == 9


def test_the_clock_offset_rises_no_faster_than_the_allowed_drift():
    validator = PoseValidator(max_age_s=0.5)
    delay = 0.0
    for k in range(6000):                                      # the delay grows 1 % of the time
        delay = 0.01 * 0.01 * k
        if validator.update(pose(k), 0.01 * k + delay) is None:
            break
    assert validator.rejected["stale"] == 1 and 0.5 < delay < 0.51  # the offset followed at 100 ppm only


def test_a_timestamp_far_ahead_of_the_stream_clock_is_rejected_as_future():
    validator = PoseValidator(MocapConfig(future_tolerance_s=0.5))
    for k in range(5):
        validator.update(pose(k), 0.01 * k)
    far = encode_pose(5_000_000_000 + 5 * PERIOD_NS + 2_000_000_000, 5, (0, 0, -1), LEVEL)
    assert validator.update(far, 0.05) is None and validator.rejected["future"] == 1
    assert validator.update(pose(6), 0.06) is not None


def test_the_clock_offset_cancels_jitter_and_measurement_times_are_in_the_runtime_clock():
    """Sender clock 1000 s ahead; delays 2 ms … 6 ms; one known 1 ms latency before stamping."""
    rng = np.random.default_rng(3)
    validator = PoseValidator(MocapConfig(latency_s=0.001))
    errors = []
    for k in range(400):
        t_true = 0.01 * k                              # measured at this time of our clock
        delay = 0.002 + 0.004 * rng.random()
        t_source_ns = int(round((t_true + 0.001 + 1000.0) * 1e9))   # stamped 1 ms after exposure
        sample = validator.update(encode_pose(t_source_ns, k, (0, 0, -1), LEVEL), t_true + 0.001 + delay)
        errors.append(sample.t_measured_s - t_true)
    errors = np.array(errors[50:])
    assert np.all(errors >= 0.0) and np.all(errors < 0.0022)      # the least delay (2 ms) + allowed drift
    assert np.ptp(errors) < 2e-4                                   # the jitter is gone
    latency = validator.latency()
    assert 0.0015 < latency["jitter_p50_s"] < 0.0025 and latency["jitter_max_s"] < 0.0041
    assert latency["delay_p50_s"] == pytest.approx(-1000.0, abs=0.01)


def test_a_shared_clock_sees_a_constant_delay_that_a_learnt_offset_takes_for_the_clock():
    """50 ms on the way for every frame; the sender stamps with our clock (SITL, PTP)."""
    measured = {}
    for clock in ("learn", "shared"):
        validator = PoseValidator(MocapConfig(clock=clock))
        samples = [validator.update(pose(k, t0_ns=0), 0.01 * k + 0.05) for k in range(100)]
        measured[clock] = np.array([s.t_measured_s for s in samples]) - 0.01 * np.arange(100)
    np.testing.assert_allclose(measured["shared"], 0.0, atol=1e-9)       # measured when it was stamped
    np.testing.assert_allclose(measured["learn"], 0.05, atol=1e-9)       # the delay is the offset's
    validator = PoseValidator(MocapConfig(clock="shared", future_tolerance_s=0.5), max_age_s=0.5)
    assert validator.update(pose(0, t0_ns=0), 0.6) is None and validator.rejected["stale"] == 1  # first too
    assert validator.update(pose(1, t0_ns=0), 0.4) is not None
    assert validator.update(pose(200, t0_ns=0), 1.0) is None and validator.rejected["future"] == 1


def test_on_a_shared_clock_a_pose_stamped_ahead_of_its_arrival_is_rejected_and_the_stream_goes_on():
    """A spoof stamped 0.3 s ahead (within the learnt clock's future tolerance) would make every
    real frame after it look out of order; on a shared clock nothing arrives before it was stamped."""
    validator = PoseValidator(MocapConfig(clock="shared"))
    for k in range(10):
        assert validator.update(pose(k, t0_ns=0), 0.01 * k + 0.004) is not None
    spoof = pose(10, t0_ns=int(0.3e9))                              # frame 10, stamped 0.4 s
    assert validator.update(spoof, 0.104) is None and validator.rejected["future"] == 1
    accepted = [validator.update(pose(k, t0_ns=0), 0.01 * k + 0.004) for k in range(11, 30)]
    assert all(s is not None for s in accepted) and validator.rejected_total == 1
    ahead = PoseValidator(MocapConfig(clock="shared", shared_clock_error_s=0.002))
    assert ahead.update(pose(0, t0_ns=0), -0.0015) is not None       # within the synchronisation error
    assert ahead.update(pose(1, t0_ns=0), 0.0070) is None and ahead.rejected["future"] == 1


@pytest.mark.parametrize("payload", [None, "pose", 68, [0] * 68, object(), np.zeros(68, np.uint8)])
def test_a_payload_that_is_not_bytes_is_rejected_as_type(payload):
    validator = PoseValidator()
    assert validator.update(payload, 0.0) is None and validator.rejected["type"] == 1


def test_random_and_mutated_payloads_never_raise_and_every_message_is_counted():
    rng = np.random.default_rng(12345)
    validator = PoseValidator()
    messages = 0
    for k in range(3000):
        kind = k % 4
        if kind == 0:
            payload = rng.bytes(int(rng.integers(0, 140)))
        elif kind == 1:
            payload = rng.bytes(POSE.size)
        else:
            good = bytearray(pose(k, (0.001 * k, 0, -1)))
            for _ in range(int(rng.integers(0, 4)) if kind == 2 else 0):
                good[int(rng.integers(0, POSE.size))] = int(rng.integers(0, 256))
            payload = bytes(good)
        validator.update(payload, 0.01 * k)
        messages += 1
    report = validator.report()
    assert report["accepted"] + report["rejected_total"] == messages
    assert report["accepted"] > 500 and set(report["rejected"]) == set(REASONS)
    json.dumps(report)
