"""Training on the runtime's own estimator (TaskConfig.runtime_estimator, quad train --runtime-estimator)."""

import numpy as np

from estimation.estimator import PoseEstimator, PoseSample
from policy.observation import ObservationBuilder, layout
from sim.state import POS, QUAT
from training.measurement import WARMUP_TICKS
from training.tasks import QuadEnv


def test_the_policy_sees_exactly_what_the_runtime_s_estimator_and_observer_make_of_the_poses():
    """Noise-free poses without latency: a PoseEstimator fed the Fleet's poses (warmed up on the
    resting vehicle, as before arming) and the runtime's ObservationBuilder give the training
    observation bit for bit."""
    name = "relative+int_err"
    env = QuadEnv("position", layout=name, runtime_estimator=True, integral_radius_m=0.5)
    obs, _ = env.reset(seed=5)
    fleet, dt = env.fleet, env.config.control_period_s
    estimator = PoseEstimator()
    position, quat = fleet.state[0, POS].copy(), fleet.state[0, QUAT].copy()
    for k in range(WARMUP_TICKS):
        t = (k - WARMUP_TICKS + 1) * dt
        estimator.update(PoseSample(0, 0, position, quat, t), t)
    builder = ObservationBuilder.for_task(layout(name).obs_layout(), dt, "position", env.config.to_dict())
    builder.reset()
    estimate = estimator.predict(0.0)
    rng = np.random.default_rng(1)
    action = None
    for k in range(60):
        mine = builder.update(estimate, fleet.target[0], action)
        np.testing.assert_array_equal(mine[0], obs, err_msg=f"step {k}")
        action = np.clip(0.6 + 0.1 * rng.standard_normal(4), -1, 1)
        obs, *_ = env.step(action)
        t = (k + 1) * dt
        sample = PoseSample(0, 0, fleet.state[0, POS].copy(), fleet.state[0, QUAT].copy(), t)
        estimate = estimator.update(sample, t)
    assert np.abs(estimate.velocity_body).max() > 0.1          # it flew: the estimate moved


def test_with_mocap_noise_the_estimate_of_a_resting_vehicle_is_settled_at_the_start():
    env = QuadEnv("position", runtime_estimator=True,
                  noise={"position_sigma_m": 0.0005, "attitude_sigma_rad": 0.0035})
    env.reset(seed=2)
    fleet = env.fleet
    pos, vel, euler, rates = (a[0] for a in fleet._kinematics)
    assert np.abs(pos - fleet.state[0, POS]).max() < 0.002
    assert np.abs(vel).max() < 0.05 and np.abs(rates).max() < 0.2
    assert env.config.to_dict()["runtime_estimator"] is True
