"""TD3/DDPG (training.td3): update, targets, replay, seeded determinism, collection, checkpoints."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch

from training import presets
from training.td3 import (
    Batch,
    ReplayBuffer,
    RunningMeanStd,
    TD3Config,
    ddpg_config,
    load_checkpoint,
    make_state,
    read_loop_file,
    restore_loop,
    run,
    save_checkpoint,
    save_loop,
    smoothness_penalty,
    soft_update,
    start,
    target_actions,
    td_target,
    train,
    update,
)

OBS_DIM, ACT_DIM = 15, 4
TINY = TD3Config(actor_hidden=(16, 16), critic_hidden=(16, 16), batch_size=32, buffer_size=10_000,
                 learning_starts=64, updates_per_step=0.5, total_steps=400, seed=3)


class FakeQuadEnv(gym.Env):
    """15 observations, 4 actions in [-1, 1]: a linear system, reward −|obs|², episodes of 25
    steps (truncation) or until |obs_0| > 3 (termination)."""

    def __init__(self, terminate=True):
        self.terminate = terminate
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
        self.mix = np.random.default_rng(42).normal(0, 0.3, (OBS_DIM, ACT_DIM))

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.s = 0, self.np_random.normal(0, 1, OBS_DIM)
        return self.s.astype(np.float32), {}

    def step(self, action):
        self.t += 1
        self.s = 0.95 * self.s + self.mix @ np.asarray(action, np.float64)
        reward = -float(self.s @ self.s) / OBS_DIM
        terminated = self.terminate and bool(abs(self.s[0]) > 3)
        return self.s.astype(np.float32), reward, terminated, self.t >= 25, {}


class FakeBatchedEnv:
    """`n` FakeQuadEnv stepped together, reset in the same step (Gymnasium SAME_STEP)."""

    metadata = {"autoreset_mode": "same_step"}

    def __init__(self, n, terminate=True):
        self.envs = [FakeQuadEnv(terminate) for _ in range(n)]
        self.num_envs = n
        self.single_action_space = self.envs[0].action_space
        self.final_obs_seen = 0

    def reset(self, seed=None):
        return np.stack([e.reset(seed=None if seed is None else seed + i)[0]
                         for i, e in enumerate(self.envs)]), {}

    def step(self, actions):
        out = [e.step(a) for e, a in zip(self.envs, actions)]
        obs = np.stack([o[0] for o in out])
        term, trunc = np.array([o[2] for o in out]), np.array([o[3] for o in out])
        done = term | trunc
        final = np.empty(self.num_envs, object)
        for i in np.flatnonzero(done):
            final[i] = obs[i].copy()
            obs[i] = self.envs[i].reset()[0]
            self.final_obs_seen += 1
        return obs, np.array([o[1] for o in out]), term, trunc, {"final_obs": final, "_final_obs": done}


class FakeNextStepEnv(FakeBatchedEnv):
    """FakeBatchedEnv with Gymnasium's NEXT_STEP autoreset: the step after an episode's end
    resets that env (reward 0, no transition)."""

    metadata = {"autoreset_mode": "next_step"}

    def reset(self, seed=None):
        self.resetting = np.zeros(self.num_envs, bool)
        return super().reset(seed)

    def step(self, actions):
        out = [(e.reset()[0], 0.0, False, False, {}) if again else e.step(a)
               for e, a, again in zip(self.envs, actions, self.resetting)]
        term, trunc = np.array([o[2] for o in out]), np.array([o[3] for o in out])
        self.resetting = term | trunc
        return np.stack([o[0] for o in out]), np.array([o[1] for o in out]), term, trunc, {}


def random_batch(seed=0, n=64, terminated=0.0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(torch.randn(n, OBS_DIM, generator=g), torch.rand(n, ACT_DIM, generator=g) * 2 - 1,
                 torch.randn(n, generator=g), torch.randn(n, OBS_DIM, generator=g),
                 torch.full((n,), terminated))


def fresh_state(config=TINY):
    torch.manual_seed(config.seed)
    return make_state(config, OBS_DIM, -np.ones(ACT_DIM), np.ones(ACT_DIM))


def params(module):
    return [p.detach().clone() for p in module.parameters()]


def same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b))


def test_critic_loss_decreases_on_a_fixed_batch():
    state, batch = fresh_state(replace(TINY, critic_lr=3e-3)), random_batch()
    losses = [update(state, batch)["critic_loss"] for _ in range(200)]
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_the_actor_and_the_targets_change_only_every_policy_delay_calls(delay):
    state, batch = fresh_state(replace(TINY, policy_delay=delay)), random_batch()
    for call in range(1, 7):
        actor, target = params(state.actor), params(state.critic_target)
        metrics = update(state, batch)
        due = call % delay == 0
        assert ("actor_loss" in metrics) == due
        assert same(actor, params(state.actor)) == (not due)
        assert same(target, params(state.critic_target)) == (not due)


def test_without_delayed_updates_the_actor_changes_on_every_call():
    state, batch = fresh_state(replace(TINY, policy_delay=5, delayed_updates=False)), random_batch()
    for _ in range(3):
        actor = params(state.actor)
        assert "actor_loss" in update(state, batch)
        assert not same(actor, params(state.actor))


def test_without_caps_weights_the_smoothness_penalty_is_zero():
    state, batch = fresh_state(), random_batch()
    assert smoothness_penalty(state, batch, state.actor(batch.obs)).item() == 0.0


def test_the_temporal_caps_penalty_is_the_mean_distance_between_consecutive_actions():
    state, batch = fresh_state(replace(TINY, smooth_temporal=0.5)), random_batch()
    actions = state.actor(batch.obs)
    expected = 0.5 * torch.linalg.norm(state.actor(batch.next_obs) - actions, dim=-1).mean()
    assert smoothness_penalty(state, batch, actions).item() == pytest.approx(expected.item(), rel=1e-5)


def actor_spread(state, batch):
    """Mean distance between the actor's answers to consecutive and to perturbed observations."""
    with torch.no_grad():
        a = state.actor(batch.obs)
        temporal = torch.linalg.norm(state.actor(batch.next_obs) - a, dim=-1).mean().item()
        spatial = torch.linalg.norm(state.actor(batch.obs + 0.3 * torch.randn_like(batch.obs)) - a,
                                    dim=-1).mean().item()
    return temporal, spatial


@pytest.mark.parametrize("weights", [(1.0, 0.0), (0.0, 1.0)])
def test_caps_weights_make_the_actor_smoother_than_the_plain_actor_update(weights):
    batch = random_batch(n=256)
    spreads = []
    for temporal, spatial in [(0.0, 0.0), weights]:
        state = fresh_state(replace(TINY, smooth_temporal=temporal, smooth_spatial=spatial,
                                    smooth_sigma=0.3, policy_delay=1, actor_lr=3e-3))
        for _ in range(150):
            update(state, batch)
        spreads.append(actor_spread(state, batch))
    plain, smoothed = spreads
    which = 0 if weights[0] else 1
    assert smoothed[which] < 0.5 * plain[which]


def test_target_smoothing_noise_is_clipped_and_the_target_action_stays_in_range():
    state = fresh_state(replace(TINY, target_noise=10.0, target_noise_clip=0.3))
    obs = random_batch(n=2000).next_obs
    with torch.no_grad():
        clean = state.actor_target(obs)
        noisy = target_actions(state, obs)
    unclamped = (noisy - clean).abs()
    assert unclamped.max() <= 0.3 + 1e-6
    assert unclamped.max() > 0.29                       # σ 10: the clip is reached
    assert noisy.min() >= -1 and noisy.max() <= 1


def test_without_target_smoothing_the_target_action_is_the_target_actors():
    state = fresh_state(replace(TINY, target_smoothing=False))
    obs = random_batch().next_obs
    with torch.no_grad():
        assert torch.equal(target_actions(state, obs), state.actor_target(obs))


def test_ddpg_config_switches_off_the_three_tricks_and_keeps_the_rest():
    config = ddpg_config(presets.thesis)
    assert not config.clipped_double_q and not config.delayed_updates and not config.target_smoothing
    assert config.policy_delay == 1
    assert replace(config, clipped_double_q=True, delayed_updates=True, target_smoothing=True,
                   policy_delay=2) == presets.thesis


def test_ddpg_bootstraps_from_its_single_critic_target():
    state, batch = fresh_state(ddpg_config(TINY)), random_batch()
    assert state.critic.weights[0].shape[0] == 1 and state.critic_target.weights[0].shape[0] == 1
    with torch.no_grad():
        q_next = state.critic_target(batch.next_obs, state.actor_target(batch.next_obs))[0]
    torch.testing.assert_close(td_target(state, batch), batch.rewards + TINY.gamma * q_next)


def test_td3_bootstraps_from_the_smaller_of_its_two_critic_targets():
    state, batch = fresh_state(replace(TINY, target_smoothing=False)), random_batch()
    with torch.no_grad():
        q = state.critic_target(batch.next_obs, state.actor_target(batch.next_obs))
    assert q.shape == (2, len(batch.obs)) and not torch.equal(q[0], q[1])
    expected = batch.rewards + TINY.gamma * torch.minimum(q[0], q[1])
    torch.testing.assert_close(td_target(state, batch), expected)


def test_terminated_transitions_do_not_bootstrap():
    state, batch = fresh_state(), random_batch(terminated=1.0)
    torch.testing.assert_close(td_target(state, batch), batch.rewards)


def test_soft_update_moves_every_target_parameter_by_tau():
    a, b = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = params(a)
    soft_update(a, b, 0.25)
    for old, new, src in zip(before, a.parameters(), b.parameters()):
        torch.testing.assert_close(new, 0.75 * old + 0.25 * src)


def test_the_replay_buffer_wraps_around_and_keeps_the_newest_transitions():
    buf = ReplayBuffer(5, 2, 1)
    for k in range(3):
        values = np.arange(3 * k, 3 * k + 3, dtype=np.float32)
        column = values[:, None]
        buf.add(np.repeat(column, 2, 1), column, values, np.repeat(column, 2, 1), 0 * values)
    assert buf.size == 5
    assert sorted(buf.rewards.tolist()) == [4, 5, 6, 7, 8]
    batch = buf.sample(np.random.default_rng(0), 100)
    assert set(batch.rewards.tolist()) <= {4, 5, 6, 7, 8}
    assert torch.equal(batch.obs[:, 0], batch.rewards)


def test_running_mean_std_over_batches_matches_numpy_over_all_data():
    data = np.random.default_rng(0).normal(3, 2, (1000, 4))
    stats = RunningMeanStd(4)
    for chunk in np.array_split(data, 7):
        stats.update(chunk)
    np.testing.assert_allclose(stats.mean, data.mean(0), rtol=1e-12)
    np.testing.assert_allclose(stats.var, data.var(0), rtol=1e-10)


def weights(result):
    return {k: v.clone() for net in (result.state.actor, result.state.critic)
            for k, v in net.state_dict().items()}


@pytest.mark.parametrize("make_env, config", [
    (FakeQuadEnv, TINY),
    (lambda: FakeBatchedEnv(4), replace(TINY, num_envs=4, normalize_observations=True)),
])
def test_two_trainings_with_the_same_seed_give_identical_weights(make_env, config):
    first, second = train(config, make_env()), train(config, make_env())
    other = train(replace(config, seed=config.seed + 1), make_env())
    a, b, c = weights(first), weights(second), weights(other)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    np.testing.assert_array_equal(first.step_rewards, second.step_rewards)


def test_training_records_every_episode_and_every_step_reward():
    env = FakeBatchedEnv(4, terminate=False)          # every episode 25 steps, 4 per env in 100 steps
    result = train(replace(TINY, num_envs=4), env)
    assert result.env_steps == 400 and result.step_rewards.shape == (100, 4)
    assert len(result.episode_returns) == env.final_obs_seen == 16
    assert result.episode_lengths.tolist() == [25] * 16
    assert result.episode_end_steps.tolist() == [k * 100 for k in (1, 2, 3, 4) for _ in range(4)]
    per_episode = result.step_rewards.reshape(4, 25, 4).sum(1).ravel()   # [episode block, env]
    np.testing.assert_allclose(result.episode_returns, per_episode, rtol=1e-5)


@pytest.mark.parametrize("fraction, expected", [(0.5, 168), (0.1, 33), (1.0, 337)])
def test_fractional_updates_per_step_give_that_many_updates(fraction, expected):
    result = train(replace(TINY, updates_per_step=fraction), FakeQuadEnv())
    assert result.state.n_updates == expected   # (400 − 64 + 1) steps after learning_starts


def test_a_batched_env_of_a_different_size_than_the_config_is_refused():
    with pytest.raises(ValueError, match="num_envs"):
        train(TINY, FakeBatchedEnv(2))


def test_a_callback_returning_true_stops_training():
    seen = []
    result = train(TINY, FakeQuadEnv(), callback=lambda p: seen.append(p.env_steps) or p.env_steps >= 100)
    assert result.env_steps == 100 and seen[-1] == 100


def test_gymnasium_next_step_vector_envs_store_no_reset_transitions():
    env = gym.make_vec("Pendulum-v1", num_envs=2, vectorization_mode="sync")   # NEXT_STEP
    result = train(replace(TINY, num_envs=2, total_steps=500, learning_starts=500), env)
    assert result.episode_lengths.tolist() == [200, 200]          # the reset steps are not counted
    assert result.env_steps == 500 and np.isnan(result.step_rewards).sum() == 2


def test_a_checkpoint_restores_actor_critic_config_statistics_and_metadata(tmp_path):
    config = replace(TINY, normalize_observations=True, num_envs=2)
    result = train(config, FakeBatchedEnv(2))
    path = save_checkpoint(tmp_path / "ckpt.pt", result.state, obs_stats=result.obs_stats,
                           env_steps=result.env_steps, metadata={"task": "fake"})
    ckpt = load_checkpoint(path)
    assert ckpt.config == config and ckpt.env_steps == 400 and ckpt.metadata == {"task": "fake"}
    np.testing.assert_array_equal(ckpt.obs_stats.mean, result.obs_stats.mean)
    obs = random_batch().obs * 5
    with torch.no_grad():
        assert torch.equal(ckpt.actor(obs), result.state.actor(obs))
        assert torch.equal(ckpt.critic(obs, obs[:, :4]), result.state.critic(obs, obs[:, :4]))


@pytest.mark.parametrize("config", [presets.thesis, ddpg_config(presets.thesis), presets.fast],
                         ids=["thesis-td3", "thesis-ddpg", "fast"])
def test_each_preset_runs_a_short_training_on_pendulum(config):
    n = config.num_envs
    env = (gym.make("Pendulum-v1") if n == 1 else
           gym.make_vec("Pendulum-v1", num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}))
    # Pendulum has no mirror images: the fast preset's symmetric actor is a quadcopter's. Twenty
    # steps past the random ones: each preset's update (the thesis' 400-300 nets, one per step) runs
    result = train(replace(config, total_steps=420, learning_starts=400, mirror_symmetry=False), env)
    assert result.env_steps >= 420 and result.state.n_updates > 0
    assert result.state.actor.action_scale.tolist() == [2.0]       # Pendulum's ±2 N m, in the actor
    assert np.isfinite(result.step_rewards).all()


def test_a_mirror_symmetric_preset_without_mirror_maps_is_refused():
    with pytest.raises(ValueError, match="mirror"):
        train(replace(presets.fast, total_steps=100, learning_starts=50), FakeBatchedEnv(16))


@pytest.mark.parametrize("make_env, config", [
    (FakeQuadEnv, replace(TINY, normalize_observations=True)),
    (lambda: FakeBatchedEnv(4), replace(TINY, num_envs=4, smooth_spatial=0.1)),
    (lambda: FakeNextStepEnv(3), replace(TINY, num_envs=3, total_steps=420)),
], ids=["single", "batched", "next_step"])
def test_a_loop_saved_halfway_and_restored_ends_as_the_uninterrupted_training(tmp_path, make_env, config):
    straight = train(config, make_env())
    half = config.total_steps // 2
    loop = start(replace(config, total_steps=half), make_env())
    run(loop)
    save_loop(tmp_path / "resume.pt", loop, {"mine": 1})
    torch.manual_seed(12345)                      # whatever the process did since
    data = read_loop_file(tmp_path / "resume.pt")
    assert data["extra"] == {"mine": 1}
    resumed = run(restore_loop(data, config.total_steps))
    assert resumed.config == straight.config and resumed.state.n_updates == straight.state.n_updates
    a, b = weights(straight), weights(resumed)
    assert all(torch.equal(a[k], b[k]) for k in a)
    for opt in ("actor_opt", "critic_opt"):
        sa, sb = (getattr(r.state, opt).state_dict()["state"] for r in (straight, resumed))
        assert all(torch.equal(sa[i][k], sb[i][k]) for i in sa for k in sa[i])
    np.testing.assert_array_equal(straight.step_rewards, resumed.step_rewards)
    np.testing.assert_array_equal(straight.episode_end_steps, resumed.episode_end_steps)


def test_a_file_that_is_not_a_training_state_is_refused_naming_it(tmp_path):
    result = train(TINY, FakeQuadEnv())
    checkpoint = save_checkpoint(tmp_path / "final.pt", result.state)
    with pytest.raises(ValueError, match=r"final.pt: not a quadrl-td3-resume/1 file \(it is quadrl-td3-c"):
        read_loop_file(checkpoint)
    (tmp_path / "junk.pt").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="junk.pt: not a training state torch can read"):
        read_loop_file(tmp_path / "junk.pt")


def test_an_environment_that_cannot_be_pickled_is_named_when_its_state_is_saved(tmp_path):
    loop = start(replace(TINY, num_envs=2, total_steps=10, learning_starts=10),
                 gym.make_vec("Pendulum-v1", num_envs=2, vectorization_mode="sync"))
    with pytest.raises(ValueError, match="the environment cannot be pickled"):
        save_loop(tmp_path / "resume.pt", loop)
    assert not list(tmp_path.iterdir())
