import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import training.tasks  # noqa: F401  (registers the tasks)
from policy.observation import layout
from sim.dynamics import Model, step
from sim.state import POS, VEL
from training.task_config import FloorContact, Reward, Task

SPEC15 = layout("spec15")


def make(env_id, **kwargs):
    return gym.make(env_id, **kwargs).unwrapped


@pytest.mark.parametrize("env_id, reward", [("QuadHover-v0", "hover"), ("QuadPosition-v0", "type1"),
                                            ("QuadPosition-v0", "type2")])
def test_that_both_tasks_pass_the_gymnasium_checker(env_id, reward):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(make(env_id, reward=reward))


def test_that_make_takes_the_reward_by_name_and_records_the_whole_config():
    env = make("QuadPosition-v0", reward="type1", noise={"latency_ticks": 2})
    assert env.config.task is Task.POSITION and env.config.reward is Reward.TYPE1
    assert env.config.noise.latency_ticks == 2
    record = json.loads(json.dumps(env.config.to_dict()))
    assert record["reward"] == "type1" and record["episode_steps"] == 5000 and record["floor"] == "terminate"


def test_that_the_defaults_are_those_of_spec_section_6():
    hover, position = make("QuadHover-v0").config, make("QuadPosition-v0").config
    assert (hover.reward, hover.episode_steps) == (Reward.HOVER, 500)
    assert hover.initial_attitude_rad == math.radians(80)
    assert (position.reward, position.episode_steps) == (Reward.TYPE2, 5000)
    assert position.target_period_steps == 500
    assert position.control_period_s == 0.02 and position.start_z_m == -0.02


def test_that_the_hover_observation_holds_the_rig_position_and_only_the_attitude_varies():
    env = make("QuadHover-v0")
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs[SPEC15.slice("position")], [0, 0, -1])
    np.testing.assert_array_equal(obs[SPEC15.slice("velocity")], [0, 0, 0])
    np.testing.assert_array_equal(obs[SPEC15.slice("rates")], [0, 0, 0])
    np.testing.assert_array_equal(obs[SPEC15.slice("delta")], [0, 0, 0])
    euler = obs[SPEC15.slice("euler")]
    assert np.all(np.abs(euler) <= math.radians(80) + 1e-6) and np.any(euler != 0)


def test_that_on_the_hover_rig_differential_motors_roll_the_vehicle_while_its_position_stays():
    env = make("QuadHover-v0", initial_attitude_rad=0.0)
    env.reset(seed=0)
    roll_right = np.array([-0.2, 0.2, 0.2, -0.2], dtype=np.float32)   # τx = l(−T1 + T2 + T3 − T4) > 0
    for _ in range(10):
        obs, *_ = env.step(roll_right)
    np.testing.assert_array_equal(env.state[POS], [0, 0, -1])
    np.testing.assert_array_equal(env.state[VEL], [0, 0, 0])
    phi, theta, _ = obs[SPEC15.slice("euler")]
    assert phi > 0.05 and obs[SPEC15.slice("rates")][0] > 0.5 and abs(theta) < 1e-9
    np.testing.assert_array_equal(obs[SPEC15.slice("position")], [0, 0, -1])


def test_that_the_env_commands_the_simulator_with_the_linearly_mapped_rotor_speeds():
    env = make("QuadPosition-v0", floor="carry")
    env.reset(seed=1)
    before = env.state
    env.step(np.array([-1.0, 0.0, 1.0, 0.5], dtype=np.float32))
    omega = np.array([[100.0, 425.0, 750.0, 587.5]])
    expected = step(Model.from_vehicle(env.fleet.vehicle), before[None], omega, 0.02)
    np.testing.assert_allclose(env.state, expected[0], rtol=0, atol=1e-12)


def test_that_falling_to_the_floor_terminates_and_does_not_truncate():
    env = make("QuadPosition-v0")
    env.reset(seed=0)
    steps = 0
    for _ in range(20):
        _, _, terminated, truncated, _ = env.step(np.full(4, -1.0, dtype=np.float32))
        steps += 1
        if terminated:
            break
    assert terminated and not truncated and env.state[2] == 0.0 and steps < 10


def test_that_with_the_floor_carrying_the_vehicle_the_episode_goes_on():
    env = make("QuadPosition-v0", floor=FloorContact.CARRY)
    env.reset(seed=0)
    for _ in range(20):
        _, _, terminated, truncated, _ = env.step(np.full(4, -1.0, dtype=np.float32))
        assert not terminated and not truncated


def test_that_reaching_the_episode_length_truncates_and_does_not_terminate():
    env = make("QuadHover-v0", initial_attitude_rad=0.0, episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(4, dtype=np.float32))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]


def test_that_attitude_geofence_and_altitude_limits_terminate():
    env = make("QuadPosition-v0")
    fleet = env.fleet
    cases = {  # (x, y, z, φ, θ, ψ) → terminated
        (0, 0, -1, 0, 0, 0): False, (3.1, 0, -1, 0, 0, 0): True, (0, -3.1, -1, 0, 0, 0): True,
        (0, 0, -3.1, 0, 0, 0): True, (0, 0, 0.0, 0, 0, 0): True, (0, 0, -1, 1.6, 0, 0): True,
        (0, 0, -1, 0, 0, -1.6): True, (0, 0, -1, 1.5, 0, 1.5): False,
    }
    for (x, y, z, *euler), expected in cases.items():
        state = np.zeros((1, 13))
        state[0, :3] = x, y, z
        assert bool(fleet.terminated(state, np.array([euler]))[0]) is expected, (x, y, z, euler)


def test_that_a_new_target_is_drawn_every_target_period_inside_the_spec_box():
    env = make("QuadPosition-v0", floor="carry", target_period_steps=3)
    env.reset(seed=5)
    targets = [env.step(np.zeros(4, dtype=np.float32))[4]["target"] for _ in range(7)]
    assert np.array_equal(targets[0], targets[1]) and not np.array_equal(targets[1], targets[2])
    assert np.array_equal(targets[2], targets[4]) and not np.array_equal(targets[4], targets[5])
    for t in targets:
        assert abs(t[0]) < 1 and abs(t[1]) < 1 and -2 < t[2] < -1


def test_that_the_position_start_is_near_the_floor_and_within_the_spec_box():
    env = make("QuadPosition-v0")
    for seed in range(5):
        env.reset(seed=seed)
        x, y, z = env.state[POS]
        assert abs(x) < 1 and abs(y) < 1 and z == -0.02


def run(env, seed, steps=30):
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(99).uniform(-1, 1, (steps, 4)).astype(np.float32)
    out = [obs]
    for a in actions:
        obs, r, terminated, truncated, _ = env.step(a)
        out.append(np.append(obs, r))
        if terminated or truncated:
            out.append(env.reset()[0])
    return out


ROBUST = dict(layout="spec15+int_err+prev_action", estimated_velocities=True,
              noise={"position_sigma_m": 0.002, "attitude_sigma_rad": 0.01, "latency_ticks": 1},
              randomisation={"mass_rel": 0.1, "thrust_gain_rel": 0.1, "inertia_rel": 0.1,
                             "motor_lag_tau_s": (0.02, 0.06)})


def test_that_the_same_seed_gives_the_same_episodes_and_another_seed_others():
    a, b = make("QuadPosition-v0", **ROBUST), make("QuadPosition-v0", **ROBUST)
    first, again, other = run(a, 7), run(b, 7), run(b, 8)
    assert all(np.array_equal(x, y) for x, y in zip(first, again)) and len(first) == len(again)
    assert not np.array_equal(first[0], other[0])
