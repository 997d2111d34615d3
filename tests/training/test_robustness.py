import numpy as np

import training.tasks  # noqa: F401
from policy.observation import layout
from sim.rotations import to_euler
from sim.state import POS, QUAT, VEL
from training.randomisation import Randomisation
from training.tasks import QuadEnv

SPEC15 = layout("spec15")
DRAWN = {"mass_rel": 0.2, "thrust_gain_rel": 0.1, "inertia_rel": 0.3, "motor_lag_tau_s": (0.03, 0.07)}


def test_that_randomisation_draws_change_the_model_and_are_recorded():
    env = QuadEnv("position", randomisation=DRAWN)
    assert env.config.randomisation == Randomisation(**DRAWN)
    assert env.config.to_dict()["randomisation"]["motor_lag_tau_s"] == [0.03, 0.07]
    _, info = env.reset(seed=0)
    draws, model = info["randomisation"], env.fleet.models[0]
    assert model.vehicle.mass_kg == draws["mass_kg"] != 2.545
    assert 0.8 * 2.545 <= draws["mass_kg"] <= 1.2 * 2.545
    assert model.rotor_scale == (draws["thrust_gain.k"],) * 4 and draws["thrust_gain.k"] != 1.0
    assert model.inertia == (draws["inertia.ixx"], draws["inertia.iyy"], draws["inertia.izz"])
    assert model.vehicle.effects.motor_lag.tau_s == draws["motor_lag.tau_s"]
    assert env.state.shape == (17,)
    _, info_next = env.reset()
    assert info_next["randomisation"]["mass_kg"] != draws["mass_kg"]


def test_that_without_randomisation_the_vehicle_is_the_configured_one():
    env = QuadEnv("position")
    _, info = env.reset(seed=0)
    assert info["randomisation"] == {} and env.fleet.models[0].vehicle.mass_kg == 2.545


def test_that_observation_noise_has_the_configured_size():
    env = QuadEnv("position", floor="carry", noise={"position_sigma_m": 0.01, "attitude_sigma_rad": 0.02})
    errors_pos, errors_att = [], []
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        errors_pos.append(obs[SPEC15.slice("position")] - env.state[POS])
        errors_att.append(obs[SPEC15.slice("euler")] - to_euler(env.state[QUAT]))
    assert 0.007 < np.std(errors_pos) < 0.013
    assert 0.014 < np.std(errors_att) < 0.026


def test_that_latency_shows_the_pose_of_that_many_ticks_ago():
    env = QuadEnv("position", floor="carry", noise={"latency_ticks": 2})
    env.reset(seed=1)
    states, observed = [env.state], []
    for _ in range(6):
        obs, *_ = env.step(np.full(4, 0.9, dtype=np.float32))
        states.append(env.state)
        observed.append(obs)
    for k in range(2, 6):
        np.testing.assert_allclose(observed[k][SPEC15.slice("position")], states[k + 1 - 2][POS], atol=1e-6)


def test_that_estimated_velocities_follow_the_true_ones_from_differenced_poses():
    env = QuadEnv("position", floor="carry", estimated_velocities=True, velocity_filter_tau_s=0.0,
                  initial_attitude_rad=0.0)
    env.reset(seed=2)
    for _ in range(20):
        obs, *_ = env.step(np.full(4, 0.9, dtype=np.float32))
    w_true = env.state[VEL][2]
    w_est = obs[SPEC15.slice("velocity")][2]
    assert w_true < -1.0 and abs(w_est - w_true) < 0.05 * abs(w_true)


def test_that_the_error_integral_grows_with_the_observed_error():
    env = QuadEnv("position", floor="carry", layout="spec15+int_err")
    env.reset(seed=3)
    spec = layout("spec15+int_err")
    obs, *_ = env.step(np.full(4, -1.0, dtype=np.float32))
    np.testing.assert_allclose(obs[spec.slice("int_err")], 0.02 * obs[spec.slice("delta")], rtol=1e-5)
