"""training.sb3_adapter: our recipes in SB3's terms, and SB3's networks through our export unchanged."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch

from policy.loader import load_policy
from training.export import export_policy
from training.presets import PRESETS
from training.run import RunOptions, task_config, task_metadata
from training.tasks import QuadEnv
from training.td3 import ddpg_config, load_checkpoint, save_checkpoint

sb3 = pytest.importorskip("stable_baselines3")

from training.sb3_adapter import (  # noqa: E402  (after the importorskip)
    exploration_noise,
    sb3_compatible,
    sb3_kwargs,
    sb3_state,
    silent_logger,
    update_schedule,
)

SMALL = replace(PRESETS["thesis"], actor_hidden=(16, 12), critic_hidden=(16, 12), learning_starts=50,
                batch_size=32, total_steps=2_000, seed=5)


@pytest.mark.parametrize(("per_step", "envs", "expected"), [
    (1.0, 1, (1, 1)), (0.25, 16, (1, 4)), (0.1, 16, (5, 8)), (0.5, 1, (2, 1)), (2.0, 4, (1, 8))])
def test_that_fractional_updates_become_train_freq_and_gradient_steps(per_step, envs, expected):
    freq, steps = update_schedule(per_step, envs)
    assert (freq, steps) == expected
    assert steps / (freq * envs) == pytest.approx(per_step)


def test_that_a_non_positive_update_rate_is_refused():
    with pytest.raises(ValueError, match="updates_per_step must be positive, got 0"):
        update_schedule(0.0, 16)


def test_that_the_thesis_preset_maps_onto_sb3_arguments_one_for_one():
    kwargs = sb3_kwargs(replace(PRESETS["thesis"], total_steps=150_000, seed=7))
    assert kwargs["learning_rate"] == 7e-4 and kwargs["batch_size"] == 256
    assert kwargs["policy_kwargs"] == {"net_arch": [400, 300], "n_critics": 2}
    assert (kwargs["train_freq"], kwargs["gradient_steps"]) == ((1, "step"), 1)
    assert kwargs["policy_delay"] == 2
    assert (kwargs["target_policy_noise"], kwargs["target_noise_clip"]) == (0.2, 0.5)
    assert (kwargs["tau"], kwargs["gamma"]) == (0.005, 0.99)
    assert (kwargs["learning_starts"], kwargs["seed"]) == (10_000, 7)
    assert kwargs["buffer_size"] == 150_000     # never more than the run can fill


def test_that_ddpg_is_one_critic_no_delay_no_smoothing_in_sb3_too():
    kwargs = sb3_kwargs(ddpg_config(PRESETS["thesis"]))
    assert kwargs["policy_kwargs"]["n_critics"] == 1
    assert (kwargs["policy_delay"], kwargs["target_policy_noise"]) == (1, 0.0)


def test_that_what_sb3_cannot_do_is_switched_off_and_said():
    config = replace(PRESETS["fast"], mirror_symmetry=True, normalize_observations=True, critic_lr=3e-4)
    with pytest.raises(ValueError, match="mirror_symmetry"):
        sb3_kwargs(config)
    compatible, dropped = sb3_compatible(config)
    assert not compatible.mirror_symmetry and not compatible.normalize_observations
    assert compatible.critic_lr == compatible.actor_lr == config.actor_lr
    assert len(dropped) == 3 and any("one learning rate" in line for line in dropped)
    assert sb3_compatible(PRESETS["thesis"]) == (PRESETS["thesis"], [])


def test_that_sb3_exploration_noise_has_the_configs_sigma():
    noise = exploration_noise(replace(PRESETS["thesis"], exploration_noise=0.3), 4)
    draws = np.array([noise() for _ in range(4000)])
    assert draws.shape == (4000, 4)
    assert draws.std(0) == pytest.approx(np.full(4, 0.3), rel=0.08)


@pytest.fixture(scope="module")
def trained_sb3():
    """An SB3 TD3 on the hover task after a few hundred updates (the weights have moved)."""
    torch.set_num_threads(1)
    tconfig = task_config(RunOptions(task="hover"))
    env = QuadEnv("hover", config=tconfig)
    model = sb3.TD3("MlpPolicy", env, action_noise=exploration_noise(SMALL, 4), **sb3_kwargs(SMALL))
    model.set_logger(silent_logger())
    model.learn(total_timesteps=400)
    return model, task_metadata(tconfig, env)


def random_obs(n: int = 64) -> np.ndarray:
    return np.random.default_rng(1).normal(0, 1.5, (n, 15)).astype(np.float32)


def test_that_the_copied_actor_and_critics_compute_what_sb3s_do(trained_sb3):
    model, _ = trained_sb3
    assert model._n_updates > 300
    rng_before = torch.get_rng_state()
    state = sb3_state(model, SMALL)
    assert torch.equal(torch.get_rng_state(), rng_before)      # SB3's training stream untouched
    obs = random_obs()
    expected, _ = model.predict(obs, deterministic=True)
    with torch.no_grad():
        ours = state.actor(torch.from_numpy(obs)).numpy()
        targets = state.actor_target(torch.from_numpy(obs)).numpy()
        sb3_targets = model.policy.actor_target(torch.from_numpy(obs)).numpy()
        actions = torch.from_numpy(ours)
        q_ours = state.critic(torch.from_numpy(obs), actions).numpy()
        q_sb3 = np.stack([q.numpy()[:, 0] for q in model.policy.critic(torch.from_numpy(obs), actions)])
        q_target = state.critic_target(torch.from_numpy(obs), actions).numpy()
        q_sb3_target = np.stack([q.numpy()[:, 0] for q in model.policy.critic_target(torch.from_numpy(obs),
                                                                                      actions)])
    np.testing.assert_allclose(ours, expected, atol=1e-6)
    np.testing.assert_allclose(targets, sb3_targets, atol=1e-6)
    np.testing.assert_allclose(q_ours, q_sb3, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(q_target, q_sb3_target, rtol=1e-5, atol=1e-5)
    assert not np.allclose(q_ours, q_target)    # trained and target critics differ: both were copied
    assert state.n_updates == model._n_updates


def test_that_an_sb3_policy_exports_and_loads_as_a_quadrl_artifact(trained_sb3, tmp_path):
    model, metadata = trained_sb3
    checkpoint = save_checkpoint(tmp_path / "sb3.pt", sb3_state(model, SMALL), env_steps=model.num_timesteps,
                                 metadata=metadata)
    assert load_checkpoint(checkpoint).config.actor_hidden == (16, 12)
    policy = load_policy(export_policy(checkpoint, tmp_path / "sb3.onnx", {}))
    assert policy.metadata.task == "hover" and policy.metadata.train_steps == 400
    obs = random_obs()
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(policy.act(obs), expected, atol=1e-5)


def test_that_an_action_space_other_than_unit_is_refused_naming_it():
    model = sb3.TD3("MlpPolicy", gym.make("Pendulum-v1"), **sb3_kwargs(SMALL))
    with pytest.raises(ValueError, match=r"action space \[-2.0\] … \[2.0\]"):
        sb3_state(model, SMALL)


def test_that_the_batched_env_in_sb3s_api_steps_as_sb3s_own_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from training.sb3_adapter import SB3VecEnv
    from training.vector import QuadVectorEnv

    tconfig = task_config(RunOptions(task="hover"))
    ours = SB3VecEnv(QuadVectorEnv(3, "hover", config=tconfig, episode_steps=7))
    dummy = DummyVecEnv([lambda: QuadEnv("hover", config=tconfig, episode_steps=7) for _ in range(3)])
    ours.seed(11)
    dummy.seed(11)
    np.testing.assert_allclose(ours.reset(), dummy.reset(), atol=1e-6)
    rng, finished = np.random.default_rng(0), 0
    for _ in range(30):
        actions = rng.uniform(-1, 1, (3, 4)).astype(np.float32)
        ours.step_async(actions)
        dummy.step_async(actions)
        (obs_a, rew_a, done_a, info_a), (obs_b, rew_b, done_b, info_b) = ours.step_wait(), dummy.step_wait()
        np.testing.assert_allclose(obs_a, obs_b, atol=1e-6)
        np.testing.assert_allclose(rew_a, rew_b, atol=1e-6)
        np.testing.assert_array_equal(done_a, done_b)
        for a, b in zip(info_a, info_b):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                finished += 1
                np.testing.assert_allclose(a["terminal_observation"], b["terminal_observation"], atol=1e-6)
    assert finished >= 3 * 4        # episodes of 7 steps: truncations were compared
    assert ours.env_is_wrapped(gym.Wrapper) == [False] * 3
    with pytest.raises(ValueError, match="share one env"):
        ours.set_attr("x", 1, indices=[0])


def test_that_sb3_trains_on_the_batched_env(tmp_path, monkeypatch):
    """… and, with our silent logger, leaves no SB3-<date> folder in the temp directory."""
    import tempfile

    from training.sb3_adapter import SB3VecEnv
    from training.vector import QuadVectorEnv

    config = replace(SMALL, num_envs=4, updates_per_step=0.5)
    env = SB3VecEnv(QuadVectorEnv(4, "hover", config=task_config(RunOptions(task="hover"))))
    model = sb3.TD3("MlpPolicy", env, action_noise=exploration_noise(config, 4), **sb3_kwargs(config, 4))
    model.set_logger(silent_logger())
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    model.learn(total_timesteps=200)
    assert model.num_timesteps == 200
    assert list(tmp_path.iterdir()) == []
    assert model._n_updates == (200 - 48) // 4 * 2      # 2 gradient steps per vector step once learning
    assert model.replay_buffer.size() == 200 // 4
