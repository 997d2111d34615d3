"""Faults drawn per training episode (training.faults): latency, lost frames, noise, gusts, motors."""

from __future__ import annotations

import numpy as np
import pytest

from sim.state import POS, VEL
from sim.vehicle import bundled_vehicle, load_vehicle
from training.faults import Faults, faults_for_period
from training.fleet import Fleet, vehicle_rngs
from training.randomisation import Randomisation, sample_vehicle
from training.run import RunOptions, task_config
from training.task_config import TaskConfig

N = 6
CLIMB = np.full((N, 4), 0.6)
"""An action that lifts the thesis vehicle, so its pose changes every tick."""


def fleet(n: int = N, seed: int = 0, **options) -> Fleet:
    config = TaskConfig.for_task("position", floor="carry", initial_attitude_rad=0.0, **options)
    out = Fleet(config, n)
    out.reset(np.arange(n), [vehicle_rngs(seed + i) for i in range(n)])
    return out


def test_each_vehicle_sees_the_pose_of_its_own_latency_ago():
    f = fleet(faults=Faults(latency_ticks_max=4))
    latency = f.faults.latency_ticks.copy()
    assert len(set(latency.tolist())) > 1 and latency.max() <= 4          # drawn per vehicle
    np.testing.assert_array_equal(f.sensing.latency, latency)
    truth = [f.state[:, POS].copy()]
    for _ in range(8):
        f.step(CLIMB)
        truth.append(f.state[:, POS].copy())
        seen = f.sensing.kinematics()[0]
        for i in range(N):
            k = max(len(truth) - 1 - latency[i], 0)
            np.testing.assert_allclose(seen[i], truth[k][i], atol=1e-12)


def test_a_lost_frame_leaves_the_last_pose_in_view_and_the_runtime_estimator_predicts():
    f = fleet(faults=Faults(frame_loss_max=0.9))
    f.faults.frame_loss[:] = [0.0, 1.0, 1.0, 0.0, 1.0, 0.0]            # these three lose every pose
    start = f.state[:, POS].copy()
    for _ in range(10):
        f.step(CLIMB)
    seen = f.sensing.kinematics()[0]
    lost = f.faults.frame_loss == 1.0
    np.testing.assert_allclose(seen[lost], start[lost], atol=1e-12)
    np.testing.assert_allclose(seen[~lost], f.state[~lost][:, POS], atol=1e-12)
    assert (np.abs(f.state[lost][:, 2] - start[lost][:, 2]) > 0.01).all()    # they did move

    g = fleet(faults=Faults(frame_loss_max=0.9), runtime_estimator=True)
    g.faults.frame_loss[:] = 0.0
    for _ in range(25):
        g.step(CLIMB)
    g.faults.frame_loss[:] = 1.0                                        # from now on no pose arrives
    before = g.sensing.kinematics()[0].copy()
    for _ in range(5):
        g.step(CLIMB)
    after = g.sensing.kinematics()[0]
    # the estimator carries the climb on without poses: the estimate moves, up, towards the truth
    assert (after[:, 2] < before[:, 2] - 1e-4).all()
    assert np.abs(after - g.state[:, POS]).max() < np.abs(before - g.state[:, POS]).max()


def test_the_noise_scale_multiplies_the_motion_capture_sigma():
    noise = {"position_sigma_m": 0.01, "attitude_sigma_rad": 0.0}
    f = fleet(n=200, noise=noise, faults=Faults(noise_scale_max=3.0))
    scale = f.faults.noise_scale
    assert 1.0 <= scale.min() and scale.max() <= 3.0 and scale.std() > 0.3
    errors = f.sensing.kinematics()[0] - f.state[:, POS]
    ratio = np.abs(errors) / (0.01 * scale[:, None])
    assert 0.6 < np.sqrt(np.mean(ratio ** 2)) < 1.4                  # unit variance once scaled


def test_a_gust_pushes_horizontally_with_the_drawn_force_for_its_duration():
    rate = 1e6                                        # a gust starts on the first tick
    faults = Faults(gust_rate_per_s=rate, gust_force_n=(2.0, 2.0), gust_duration_s=(0.1, 0.1))
    calm, gusty = fleet(), fleet(faults=faults)
    for _ in range(5):                                # 0.1 s at 50 Hz: the whole gust
        calm.step(CLIMB)
        gusty.step(CLIMB)
    mass = calm.vehicle.mass_kg
    dv = gusty.state[:, 0:3] - calm.state[:, 0:3]     # positions: the gust moved them sideways
    assert np.abs(dv[:, 2]).max() < 1e-3              # horizontal
    horizontal = np.linalg.norm(dv[:, :2], axis=1)
    # 2 N for five ticks: each tick ends F/m·dt faster, and each later tick carries that along
    expected = 2.0 / mass * 0.02 ** 2 * sum(range(1, 5))
    np.testing.assert_allclose(horizontal, expected, rtol=0.1)
    speed = np.linalg.norm((gusty.state[:, VEL] - calm.state[:, VEL])[:, :2], axis=1)
    np.testing.assert_allclose(speed, 2.0 / mass * 0.1, rtol=0.1)


def test_the_motor_draws_give_unequal_motors_and_one_weak():
    base = load_vehicle(bundled_vehicle("thesis"))
    rand = Randomisation(motor_gain_range=(0.95, 1.05), weak_motor_range=(0.7, 0.9))
    rng = np.random.default_rng(4)
    for _ in range(20):
        vehicle, draws = sample_vehicle(base, rand, rng)
        k = np.array(vehicle.effects.motor_gains.k)
        np.testing.assert_allclose(k, [draws[f"motor_gains.k[{i}]"] for i in range(4)])
        weak = int(np.argmin(k))
        assert 0.7 * 0.95 <= k[weak] <= 0.9 * 1.05
        assert ((0.95 <= np.delete(k, weak)) & (np.delete(k, weak) <= 1.05)).all()
    with pytest.raises(ValueError, match="weak_motor_range"):
        Randomisation(weak_motor_range=(0.9, 0.7))


@pytest.mark.parametrize("field, value", [("latency_ticks_max", -1), ("frame_loss_max", 1.0),
                                          ("noise_scale_max", 0.5), ("gust_rate_per_s", -0.1),
                                          ("gust_force_n", (3.0, 1.0))])
def test_a_bad_fault_range_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"faults.{field}"):
        Faults(**{field: value})


def test_quad_train_faults_sets_the_whole_fault_set_at_the_control_period():
    config = task_config(RunOptions(task="position", train_faults=True, control_period_s=0.004))
    assert config.faults == faults_for_period(0.004) and config.faults.latency_ticks_max == 38
    assert config.randomisation.weak_motor_range == (0.7, 1.0) and config.randomisation.mass_rel == 0.1
    assert config.noise.position_sigma_m > 0                       # noise comes with it
    plain = task_config(RunOptions(task="position"))
    assert not plain.faults.enabled and not plain.randomisation.enabled
    # recorded whole and read back (a policy's task_config)
    assert TaskConfig(**{**config.to_dict()}).faults == config.faults


def test_the_fault_draws_of_a_vehicle_do_not_depend_on_the_batch():
    faults = Faults(latency_ticks_max=5, frame_loss_max=0.5, gust_rate_per_s=2.0)
    small, large = fleet(n=2, faults=faults), fleet(n=N, faults=faults)
    for _ in range(30):
        small.step(CLIMB[:2])
        large.step(CLIMB)
    np.testing.assert_array_equal(small.faults.latency_ticks, large.faults.latency_ticks[:2])
    np.testing.assert_allclose(small.state, large.state[:2], atol=1e-12)


def test_the_runtime_estimator_carries_a_late_pose_to_the_tick_with_the_vehicle_model():
    errors = {}
    for prediction in ("pose", "vehicle"):
        f = fleet(faults=Faults(latency_ticks_max=5), runtime_estimator=True, estimator_prediction=prediction)
        f.sensing.latency[:] = 5                           # 100 ms late, in the poses' stamps
        for _ in range(30):
            f.step(CLIMB)
        late = np.abs(f.sensing.delayed()[:, :3] - f.state[:, POS]).max()
        errors[prediction] = np.abs(f.sensing.kinematics()[0] - f.state[:, POS]).max()
        assert late > 0.03                                 # what the 100 ms alone would cost
    assert errors["vehicle"] < 0.05 * late and errors["vehicle"] < errors["pose"]


def test_quad_train_faults_records_the_vehicle_prediction_its_runtime_estimator_learned_on():
    from training.run import build

    _, _, metadata = build(RunOptions(task="position", train_faults=True, runtime_estimator=True,
                                      steps=1))
    assert metadata["estimator_config"]["prediction"] == "vehicle"
    assert metadata["task_config"]["estimator_prediction"] == "vehicle"
