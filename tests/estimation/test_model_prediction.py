"""The vehicle prediction (estimation.model_prediction, EstimatorConfig.prediction 'vehicle'), the
innovation gates and re-seating, and latency compensation on a flight 50 ms late."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.estimator import EstimatorConfig, PoseEstimator, PoseSample
from firmware_py.config import MocapConfig
from firmware_py.pose import PoseValidator
from sim import rotations
from sim.dynamics import Model, step
from sim.state import POS, QUAT, RATE, VEL, initial_state
from sim.vehicle import bundled_vehicle, load_vehicle
from wire.messages import encode_pose

THESIS = load_vehicle(bundled_vehicle("thesis"))
VEHICLE = EstimatorConfig(prediction="vehicle")
PERIOD = 0.02


def hover_commands(ticks: int, seed: int = 0) -> np.ndarray:
    """Hover speed with a differential that rolls, pitches and yaws the vehicle a little."""
    rng = np.random.default_rng(seed)
    hover = THESIS.hover_command()
    return hover + rng.uniform(-15.0, 15.0, (ticks, 4))


def test_the_prediction_between_poses_is_the_simulator_s_step():
    """One pose seats the estimator (at rest, tilted); from then on, with no pose, its estimate at
    each tick is sim.dynamics.step of the commands sent, to rounding."""
    q0 = rotations.from_euler(0.1, -0.05, 0.3)
    est = PoseEstimator(VEHICLE, THESIS)
    est.update(PoseSample(0, 0, np.array([0.2, -0.1, -1.0]), q0, 0.0), 0.0)
    model = Model.from_vehicle(THESIS)
    truth = initial_state(1, position=(0.2, -0.1, -1.0), euler=(0.1, -0.05, 0.3))
    commands = hover_commands(20)
    for k, command in enumerate(commands):
        est.command_sent(k * PERIOD, command)
        truth = step(model, truth, command[None, :], PERIOD)
        estimate = est.update(None, (k + 1) * PERIOD)
        np.testing.assert_allclose(estimate.position, truth[0, POS], rtol=0, atol=1e-12)
        np.testing.assert_allclose(estimate.quaternion, truth[0, QUAT], rtol=0, atol=1e-12)
        np.testing.assert_allclose(estimate.velocity_body, truth[0, VEL], rtol=0, atol=1e-12)
        np.testing.assert_allclose(estimate.rates, truth[0, RATE], rtol=0, atol=1e-12)
    assert np.abs(truth[0, RATE]).max() > 0.05           # the commands did turn it
    # the pose prediction knows no torques: it holds the rates it had
    pose_only = PoseEstimator()
    pose_only.update(PoseSample(0, 0, np.array([0.2, -0.1, -1.0]), q0, 0.0), 0.0)
    np.testing.assert_array_equal(pose_only.update(None, 0.4).rates, 0.0)


def test_the_vehicle_prediction_needs_the_vehicle_and_a_known_mode():
    with pytest.raises(ValueError, match="needs the vehicle"):
        PoseEstimator(VEHICLE)
    with pytest.raises(ValueError, match="'pose' or 'vehicle'"):
        PoseEstimator(EstimatorConfig(prediction="imu"), THESIS)


class Hover:
    """A vehicle flown open-loop on hover_commands, its 100 Hz poses through the runtime's validator
    (σ 0.5 mm / 0.2°) into a vehicle-prediction estimator ticking at 100 Hz."""

    def __init__(self, ticks: int = 150, seed: int = 1):
        self.model = Model.from_vehicle(THESIS)
        self.commands = hover_commands(ticks, seed)
        rng = np.random.default_rng(seed)
        x, self.true, self.measured = initial_state(1, position=(0.0, 0.0, -1.0)), [], []
        for command in self.commands:
            self.true.append(x[0].copy())
            pos = x[0, POS] + rng.normal(0, 5e-4, 3)
            quat = rotations.multiply(x[0, QUAT], rotations.from_euler(*rng.normal(0, np.radians(0.2), 3)))
            self.measured.append((pos, quat))
            x = step(self.model, x, command[None, :], 0.01)

    def fly(self, replace=None, lose=()):
        """Estimates per tick; `replace`: {tick: (position, quaternion)} sent instead of the frame."""
        validator, est = PoseValidator(), PoseEstimator(VEHICLE, THESIS)
        replace = replace or {}
        out = []
        for k, command in enumerate(self.commands):
            t = 0.01 * k
            sample = None
            if k not in lose:
                pos, quat = replace.get(k, self.measured[k])
                sample = validator.update(encode_pose(10**9 + k * 10**7, k, pos, quat), t)
            out.append(est.update(sample, t))
            est.command_sent(t, command)
        return out, validator, est


@pytest.fixture(scope="module")
def hover():
    return Hover()


def shifted(hover: Hover, k: int, offset) -> tuple[np.ndarray, np.ndarray]:
    pos, quat = hover.measured[k]
    return pos + np.asarray(offset, float), quat


def test_a_spoofed_frame_the_validator_passes_is_rejected_at_the_gate_as_if_it_were_lost(hover):
    """5 cm off in position, or 8° off in attitude: within the validator's jump limit (0.12 m a
    frame), far outside the prediction's."""
    lost, _, _ = hover.fly(lose={60, 90})
    tilted = rotations.multiply(hover.measured[90][1], rotations.from_euler(np.radians(8), 0.0, 0.0))
    spoofed, validator, est = hover.fly(replace={60: shifted(hover, 60, (0.05, 0.0, 0.0)),
                                                 90: (hover.measured[90][0], tilted)})
    assert validator.rejected_total == 0                       # the validator saw nothing wrong
    assert (est.gated_position, est.gated_attitude, est.reinits) == (1, 1, 0)
    for a, b in zip(lost, spoofed):                            # the filter never saw them
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.rates, b.rates)


def test_a_single_jump_is_not_accepted_and_a_real_jump_re_seats_after_reseat_frames(hover):
    """A relocation of 6 cm from tick 50 on (below the validator's jump limit): the first
    reseat_frames − 1 frames are rejected, the next restarts the filters there; a lone jump, or
    jumps interleaved with the real stream, never do."""
    k_frames = VEHICLE.reseat_frames
    jump = {k: shifted(hover, k, (0.0, 0.06, 0.0)) for k in range(50, len(hover.commands))}
    estimates, _, est = hover.fly(replace=jump)
    assert est.reinits == 1 and est.gated_position == k_frames - 1
    for k in range(50, 50 + k_frames - 1):                      # still on the old stream
        assert abs(estimates[k].position[1] - hover.true[k][1]) < 0.01
    for k in range(50 + k_frames, len(hover.commands)):         # on the new one
        assert abs(estimates[k].position[1] - (hover.true[k][1] + 0.06)) < 0.01
    _, _, lone = hover.fly(replace={50: jump[50]})
    assert lone.reinits == 0 and lone.gated_position == 1
    _, _, interleaved = hover.fly(replace={k: jump[k] for k in range(50, 100, 2)})
    assert interleaved.reinits == 0 and interleaved.gated_position == 25
    scattered = {k: shifted(hover, k, (0.03 * (-1) ** k, 0.04, 0.0)) for k in range(50, 60)}
    _, _, spoofer = hover.fly(replace=scattered)                 # far, but not one offset
    assert spoofer.reinits == 0 and spoofer.gated_position == 10


def test_latency_compensation_reduces_the_error_of_a_flight_50_ms_late(bench, square_z_flight):
    """The bench's PID square_z flight, frames 50 ms late: a shared clock shows the delay and the
    vehicle prediction carries the estimate over it; a learnt offset takes the delay for the
    clock's, and the estimate lags by it."""
    flight = square_z_flight
    late = (0.05, 0.05)
    hidden = bench.run_estimator(flight, VEHICLE, delay_s=late)
    seen = bench.run_estimator(flight, VEHICLE, delay_s=late, mocap=MocapConfig(clock="shared"))
    (vel_hidden, rate_hidden), (vel_seen, rate_seen) = hidden.rmse(), seen.rmse()
    assert np.all(vel_seen <= 0.05) and np.all(rate_seen <= 0.1), (vel_seen, rate_seen)
    assert vel_seen.max() < 0.8 * vel_hidden.max(), (vel_seen, vel_hidden)
    assert rate_seen.max() < 0.8 * rate_hidden.max(), (rate_seen, rate_hidden)
