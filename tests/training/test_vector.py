import gymnasium as gym
import numpy as np
import pytest

import training.tasks  # noqa: F401
from training.tasks import QuadEnv
from training.vector import QuadVectorEnv

ROBUST = dict(layout="spec15+int_err+prev_action", estimated_velocities=True,
              noise={"position_sigma_m": 0.002, "attitude_sigma_rad": 0.01, "latency_ticks": 1},
              randomisation={"mass_rel": 0.1, "thrust_gain_rel": 0.1, "inertia_rel": 0.1,
                             "motor_lag_tau_s": (0.02, 0.06)})


@pytest.mark.parametrize("task, options", [("position", {}), ("position", ROBUST), ("hover", ROBUST),
                                           ("position", dict(ROBUST, floor="carry", target_period_steps=4))])
def test_that_the_batched_env_equals_single_envs_stepped_with_the_same_actions_and_seeds(task, options):
    n, steps, seed = 4, 25, 11
    vec = QuadVectorEnv(n, task=task, **options)
    singles = [QuadEnv(task, **options) for _ in range(n)]
    obs_v, _ = vec.reset(seed=seed)
    obs_s = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(singles)])
    np.testing.assert_array_equal(obs_v, obs_s)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 4)).astype(np.float32)
    resets = 0
    for a in actions:
        obs_v, r_v, term_v, trunc_v, info = vec.step(a)
        for i, env in enumerate(singles):
            obs, r, term, trunc, _ = env.step(a[i])
            assert (term, trunc) == (term_v[i], trunc_v[i])
            assert r == pytest.approx(r_v[i], abs=1e-12)
            if not (term or trunc):
                np.testing.assert_allclose(vec.fleet.state[i], env.state, rtol=0, atol=1e-12)
            else:
                np.testing.assert_allclose(info["final_obs"][i], obs, atol=1e-6)
                obs, _ = env.reset()
                resets += 1
                np.testing.assert_allclose(vec.fleet.state[i], env.state, rtol=0, atol=1e-12)
            np.testing.assert_allclose(obs_v[i], obs, atol=1e-6)
    if task == "position" and "floor" not in options:
        assert resets > 0   # the comparison went through auto-resets


def test_that_make_vec_builds_the_batched_env_with_the_task_options():
    env = gym.make_vec("QuadHover-v0", num_envs=3, reward="hover", layout="spec15+prev_action")
    assert isinstance(env, QuadVectorEnv) and env.config.task.value == "hover"
    obs, info = env.reset(seed=[5, 6, 7])
    assert obs.shape == (3, 19) and obs.dtype == np.float32 and len(info["randomisation"]) == 3
    obs, reward, terminated, truncated, _ = env.step(np.zeros((3, 4), dtype=np.float32))
    assert reward.shape == terminated.shape == truncated.shape == (3,)


def test_that_a_finished_vehicle_restarts_in_the_same_step_and_reports_its_episode():
    env = QuadVectorEnv(2, task="position")
    env.reset(seed=0)
    for _ in range(20):
        obs, _, terminated, _, info = env.step(np.full((2, 4), -1.0, dtype=np.float32))
        if terminated.any():
            break
    assert info["_final_obs"].tolist() == terminated.tolist()
    i = int(np.flatnonzero(terminated)[0])
    assert info["final_obs"][i][2] == 0.0 and obs[i][2] == pytest.approx(-0.02)
    assert info["episode_length"][i] > 0 and env.fleet.tick[i] == 0
