"""TD3 (Fujimoto et al. 2018), and DDPG as TD3 with its three tricks switched off.

One code path, built from importable functions: `make_state` builds the networks and
optimisers, `update(state, batch)` is one gradient step, `train(config, env)` collects
experience from a single or a batched environment and calls `update`. The action scale
lives in the actor (buffers that travel with the weights), so an environment sees actions
in its own units and the exported actor emits them.
"""

from __future__ import annotations

import math
import pickle
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

OBS_CLIP = 10.0   # normalised observations are clipped to ±this (as SB3's VecNormalize)


@dataclass(frozen=True)
class TD3Config:
    actor_hidden: tuple[int, ...] = (400, 300)
    """hidden layer widths of the actor (ReLU, tanh output)"""
    critic_hidden: tuple[int, ...] = (400, 300)
    """hidden layer widths of each critic (ReLU, linear output)"""
    actor_lr: float = 7e-4
    """Adam learning rate of the actor"""
    critic_lr: float = 7e-4
    """Adam learning rate of the critics"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.005
    """target networks move this fraction towards the trained ones per target update"""
    batch_size: int = 256
    """transitions per gradient step"""
    buffer_size: int = 1_000_000
    """replay buffer capacity in transitions"""
    exploration_noise: float = 0.2
    """σ of the Gaussian exploration noise, in units of half the action range"""
    target_noise: float = 0.2
    """σ of the target policy smoothing noise, in units of half the action range"""
    target_noise_clip: float = 0.5
    """the smoothing noise is clipped to ±this, in units of half the action range"""
    policy_delay: int = 2
    """critic updates per actor and target update (used when delayed_updates)"""
    learning_starts: int = 10_000
    """environment steps of uniformly random actions before the first update"""
    updates_per_step: float = 1.0
    """gradient steps per environment step (fractional: 0.1 = one per ten steps)"""
    clipped_double_q: bool = True
    """two critics, the target is the smaller of their estimates (one critic if False)"""
    delayed_updates: bool = True
    """update actor and targets every policy_delay critic updates (every update if False)"""
    target_smoothing: bool = True
    """add clipped noise to the target action"""
    normalize_observations: bool = False
    """running mean/std normalisation of observations (inside the actor, exported with it)"""
    mirror_symmetry: bool = False
    """average the actor over the vehicle's mirror images (training.symmetry): exactly
    equivariant, no steady tilt at symmetric states; needs the observation names"""
    smooth_temporal: float = 0.0
    """CAPS temporal weight λ_T (Mysore et al. 2021): the actor also pays λ_T·mean|Q|·‖π(s) −
    π(s')‖, consecutive actions in half-range units, against motor chatter; 0: off"""
    smooth_spatial: float = 0.0
    """CAPS spatial weight λ_S: the actor also pays λ_S·mean|Q|·‖π(s) − π(s + ε)‖, ε ~ N(0,
    smooth_sigma²) per observation value (a flatter, lower-gain policy); 0: off"""
    smooth_sigma: float = 0.05
    """σ of the CAPS spatial perturbation, in observation units"""
    num_envs: int = 1
    """environments collected from at once; train() checks the env it is given"""
    torch_threads: int = 1
    """torch intra-op threads (fixed for reproducible timings)"""
    seed: int = 0
    """seeds torch, the numpy generator and the environment"""
    total_steps: int = 1_000_000
    """environment steps (transitions, summed over parallel environments)"""


def ddpg_config(base: TD3Config | None = None, **overrides: Any) -> TD3Config:
    """DDPG: `base` (default TD3Config()) with one critic, no delay, no target smoothing."""
    return replace(base or TD3Config(), clipped_double_q=False, delayed_updates=False, policy_delay=1,
                   target_smoothing=False, **overrides)


# --- networks ---------------------------------------------------------------------------------


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """obs → (normalise, clip) → MLP → tanh → scale to [action_low, action_high].

    With `mirror` = (obs maps [G, D, D], action maps [G, A, A]) the MLP sees every mirror
    image of the observation and its answers are mapped back and averaged (training.symmetry).
    """

    def __init__(self, obs_dim: int, action_low: np.ndarray, action_high: np.ndarray,
                 hidden: tuple[int, ...], normalize: bool = False,
                 mirror: tuple[np.ndarray, np.ndarray] | None = None):
        super().__init__()
        self.normalize = normalize
        low, high = (torch.as_tensor(np.asarray(b, np.float32)) for b in (action_low, action_high))
        self.net = mlp([obs_dim, *hidden, len(low)])
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        self.register_buffer("action_scale", (high - low) / 2)
        self.register_buffer("action_bias", (high + low) / 2)
        self.mirrored = mirror is not None
        if self.mirrored:
            # stored transposed: row vectors are multiplied from the right
            self.register_buffer("mirror_obs", torch.as_tensor(np.asarray(mirror[0], np.float32)).mT.clone())
            self.register_buffer("mirror_act", torch.as_tensor(np.asarray(mirror[1], np.float32)).mT.clone())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.mirrored:
            images = torch.matmul(obs, self.mirror_obs)                 # [G, N, D]
            squashed = torch.tanh(self.net(normalized(self, images)))
            squashed = torch.matmul(squashed, self.mirror_act).mean(0)  # [N, A]
        else:
            squashed = torch.tanh(self.net(normalized(self, obs)))
        return squashed * self.action_scale + self.action_bias

    def mirror_maps(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The (obs maps, action maps) it was built with, or None."""
        if not self.mirrored:
            return None
        return self.mirror_obs.mT.numpy().copy(), self.mirror_act.mT.numpy().copy()


def normalized(net: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """(obs − mean) / std clipped to ±OBS_CLIP with the net's buffers, if it normalises."""
    if not net.normalize:
        return obs
    return ((obs - net.obs_mean) / net.obs_std).clamp(-OBS_CLIP, OBS_CLIP)


class Critics(nn.Module):
    """`n` independent Q(obs, action) networks evaluated together as one batched MLP."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], n: int, normalize: bool = False):
        super().__init__()
        self.normalize = normalize
        sizes = [obs_dim + act_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for n_in, n_out in zip(sizes[:-1], sizes[1:]):
            bound = 1 / math.sqrt(n_in)   # nn.Linear's default initialisation
            self.weights.append(nn.Parameter(torch.empty(n, n_in, n_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n, 1, n_out).uniform_(-bound, bound)))
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))

    def forward(self, obs: torch.Tensor, action: torch.Tensor, members: slice = slice(None)) -> torch.Tensor:
        """Q-values [n, B] of the selected members."""
        x = torch.cat([normalized(self, obs), action], dim=-1)
        x = x.expand(self.weights[0][members].shape[0], *x.shape)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b[members], x, w[members])
            if i < len(self.weights) - 1:
                x = torch.relu(x)
        return x.squeeze(-1)


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target ← (1 − τ) target + τ source, for every parameter."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.lerp_(s, tau)


# --- observation statistics and replay ---------------------------------------------------------


class RunningMeanStd:
    """Mean and variance of every observation seen so far (parallel Welford update)."""

    def __init__(self, dim: int):
        self.mean, self.var, self.count = np.zeros(dim), np.ones(dim), 0

    def update(self, x: np.ndarray) -> None:
        n = len(x)
        mean, var = x.mean(0), x.var(0)
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta**2 * self.count * n / total
        self.mean, self.var, self.count = self.mean + delta * n / total, m2 / total, total

    @property
    def std(self) -> np.ndarray:
        return np.maximum(np.sqrt(self.var), 1e-3)


class Batch(NamedTuple):
    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor


class ReplayBuffer:
    """Preallocated ring buffer of transitions (float32 numpy arrays)."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        self.capacity, self.size, self.pos = capacity, 0, 0
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros((capacity, act_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.float32)

    def add(self, obs, actions, rewards, next_obs, terminated) -> None:
        """Append a batch of transitions [n, ...], overwriting the oldest when full."""
        idx = (self.pos + np.arange(len(obs))) % self.capacity
        self.obs[idx], self.actions[idx], self.rewards[idx] = obs, actions, rewards
        self.next_obs[idx], self.terminated[idx] = next_obs, terminated
        self.pos = int(idx[-1] + 1) % self.capacity
        self.size = min(self.size + len(obs), self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int) -> Batch:
        idx = rng.integers(0, self.size, batch_size)
        arrays = (self.obs, self.actions, self.rewards, self.next_obs, self.terminated)
        return Batch(*(torch.from_numpy(a[idx]) for a in arrays))


# --- the algorithm ------------------------------------------------------------------------------


@dataclass
class TD3State:
    """Everything `update` reads and changes."""

    config: TD3Config
    actor: Actor
    actor_target: Actor
    critic: Critics
    critic_target: Critics
    actor_opt: torch.optim.Optimizer
    critic_opt: torch.optim.Optimizer
    generator: torch.Generator = field(repr=False)
    """draws the target smoothing noise"""
    n_updates: int = 0


def make_state(config: TD3Config, obs_dim: int, action_low, action_high,
               mirror: tuple[np.ndarray, np.ndarray] | None = None) -> TD3State:
    """Fresh networks (torch's global RNG, seed it first), targets as copies, Adam optimisers.

    `mirror`: the symmetry maps of training.symmetry.mirror_group, required when
    config.mirror_symmetry (and ignored otherwise)."""
    act_dim = len(action_low)
    n_critics, norm = (2 if config.clipped_double_q else 1), config.normalize_observations
    if config.mirror_symmetry and mirror is None:
        raise ValueError("mirror_symmetry needs the mirror maps of the observation layout")
    mirror = mirror if config.mirror_symmetry else None
    actor = Actor(obs_dim, action_low, action_high, config.actor_hidden, norm, mirror)
    critic = Critics(obs_dim, act_dim, config.critic_hidden, n_critics, norm)
    actor_target = Actor(obs_dim, action_low, action_high, config.actor_hidden, norm, mirror)
    critic_target = Critics(obs_dim, act_dim, config.critic_hidden, n_critics, norm)
    actor_target.load_state_dict(actor.state_dict())
    critic_target.load_state_dict(critic.state_dict())
    return TD3State(config, actor, actor_target, critic, critic_target,
                    torch.optim.Adam(actor.parameters(), lr=config.actor_lr, fused=True),
                    torch.optim.Adam(critic.parameters(), lr=config.critic_lr, fused=True),
                    torch.Generator().manual_seed(config.seed + 1))


def target_actions(state: TD3State, next_obs: torch.Tensor) -> torch.Tensor:
    """π'(s'), plus clipped Gaussian noise and clipped to the action range if target_smoothing."""
    cfg, actor = state.config, state.actor_target
    action = actor(next_obs)
    if not cfg.target_smoothing:
        return action
    noise = torch.randn(action.shape, generator=state.generator) * cfg.target_noise
    noise = noise.clamp(-cfg.target_noise_clip, cfg.target_noise_clip) * actor.action_scale
    low, high = actor.action_bias - actor.action_scale, actor.action_bias + actor.action_scale
    return torch.clamp(action + noise, low, high)


def td_target(state: TD3State, batch: Batch) -> torch.Tensor:
    """r + γ (1 − terminated) min_i Q'_i(s', a'): the minimum over one critic is that critic."""
    with torch.no_grad():
        q_next = state.critic_target(batch.next_obs, target_actions(state, batch.next_obs)).min(0).values
        return batch.rewards + state.config.gamma * (1 - batch.terminated) * q_next


def actor_update_due(state: TD3State) -> bool:
    delay = state.config.policy_delay if state.config.delayed_updates else 1
    return state.n_updates % delay == 0


def action_distance(a: torch.Tensor, b: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """Mean Euclidean distance between two action batches in half-range units (ε keeps the
    gradient finite at zero)."""
    return torch.sqrt(torch.square((a - b) / scale).sum(-1) + 1e-8).mean()


def smoothness_penalty(state: TD3State, batch: Batch, actions: torch.Tensor) -> torch.Tensor:
    """CAPS (Mysore et al. 2021, "Regularizing action policies for smooth control"): temporal
    λ_T‖π(s) − π(s')‖ plus spatial λ_S‖π(s) − π(s + ε)‖, in units of the critic's scale
    (the caller multiplies by mean|Q|, so one weight means the same for any reward scale)."""
    cfg, actor = state.config, state.actor
    penalty = torch.zeros(())
    if cfg.smooth_temporal > 0:
        penalty = penalty + cfg.smooth_temporal * action_distance(actor(batch.next_obs), actions,
                                                                  actor.action_scale)
    if cfg.smooth_spatial > 0:
        noise = torch.randn(batch.obs.shape, generator=state.generator) * cfg.smooth_sigma
        penalty = penalty + cfg.smooth_spatial * action_distance(actor(batch.obs + noise), actions,
                                                                 actor.action_scale)
    return penalty


def update(state: TD3State, batch: Batch) -> dict[str, float]:
    """One critic step; every policy_delay-th call also an actor step and the target updates."""
    y = td_target(state, batch)
    q = state.critic(batch.obs, batch.actions)
    critic_loss = ((q - y) ** 2).mean(1).sum()
    state.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    state.critic_opt.step()
    state.n_updates += 1
    metrics = {"critic_loss": critic_loss.item(), "q_mean": q[0].mean().item()}
    if actor_update_due(state):
        actions = state.actor(batch.obs)
        q_pi = state.critic(batch.obs, actions, slice(0, 1))
        actor_loss = -q_pi.mean() + q_pi.abs().mean().detach() * smoothness_penalty(state, batch, actions)
        state.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        state.actor_opt.step()
        soft_update(state.actor_target, state.actor, state.config.tau)
        soft_update(state.critic_target, state.critic, state.config.tau)
        metrics["actor_loss"] = actor_loss.item()
    return metrics


def set_obs_stats(state: TD3State, stats: RunningMeanStd) -> None:
    """Copy the running statistics into every network's normalisation buffers."""
    mean = torch.as_tensor(stats.mean, dtype=torch.float32)
    std = torch.as_tensor(stats.std, dtype=torch.float32)
    for net in (state.actor, state.actor_target, state.critic, state.critic_target):
        net.obs_mean.copy_(mean)
        net.obs_std.copy_(std)


# --- collection ----------------------------------------------------------------------------------


class SingleAsBatch:
    """A single Gymnasium env seen as a batch of one that resets itself (Gymnasium's
    SAME_STEP convention: the returned obs is the new episode's, the last one is in
    info["final_obs"])."""

    num_envs = 1

    def __init__(self, env):
        self.env = env
        self.single_action_space = env.action_space
        self.metadata = {"autoreset_mode": "same_step"}

    def reset(self, seed: int | None = None):
        obs, info = self.env.reset(seed=seed)
        return np.asarray(obs)[None], info

    def step(self, actions: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(actions[0])
        info = {}
        if terminated or truncated:
            info = {"final_obs": np.asarray(obs)[None], "_final_obs": np.ones(1, bool)}
            obs, _ = self.env.reset()
        return (np.asarray(obs)[None], np.array([reward], np.float64), np.array([terminated]),
                np.array([truncated]), info)


def autoreset_mode(env) -> str:
    """'same_step' or 'next_step' (Gymnasium's vector env conventions); others are refused."""
    mode = str(getattr(env, "metadata", {}).get("autoreset_mode", "same_step"))
    mode = mode.lower().replace("autoresetmode.", "").replace("_", "").replace(" ", "")
    if mode.startswith("same"):
        return "same_step"
    if mode.startswith("next"):
        return "next_step"
    raise ValueError(f"a batched env must reset finished episodes itself (autoreset_mode {mode!r})")


class Progress(NamedTuple):
    env_steps: int
    episode_returns: list[float]
    metrics: dict[str, float]
    state: TD3State
    loop: Loop | None = None
    """the whole training state (episode lengths, replay, random streams): what `save_loop` writes"""


@dataclass
class TrainResult:
    config: TD3Config
    state: TD3State
    obs_stats: RunningMeanStd | None
    """the observation statistics, if normalize_observations"""
    episode_returns: np.ndarray
    """undiscounted return of every finished episode, in the order they finished"""
    episode_lengths: np.ndarray
    episode_end_steps: np.ndarray
    """env steps collected (all environments) when each episode finished"""
    step_rewards: np.ndarray
    """[iterations, num_envs]: every environment's reward at every collection step (NaN where a
    NEXT_STEP env was resetting)"""
    env_steps: int
    wall_s: float


@dataclass
class Loop:
    """Everything `train` carries from one collection step to the next: the learner, the
    replay buffer, the random streams, the environment and the record so far. Saved whole
    (`save_loop`), it is what a resumed run continues from, step for step."""

    config: TD3Config
    env: Any
    """the batched environment (a single one inside SingleAsBatch)"""
    state: TD3State
    buffer: ReplayBuffer
    stats: RunningMeanStd | None
    rng: np.random.Generator
    """draws the random actions, the exploration noise and the replay samples"""
    obs: np.ndarray
    """the observation each vehicle acts on next [N, D]"""
    warm: bool
    """started from a checkpoint: its actor flies the first learning_starts steps"""
    valid: np.ndarray
    """NEXT_STEP: whether each vehicle's next step is a transition (not its reset) [N]"""
    ep_return: np.ndarray
    ep_length: np.ndarray
    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    end_steps: list[int] = field(default_factory=list)
    step_rewards: list[np.ndarray] = field(default_factory=list)
    steps: int = 0
    """environment steps (transitions) collected"""
    owed: float = 0.0
    """gradient updates due and not yet made (fractional updates_per_step)"""
    metrics: dict[str, float] = field(default_factory=dict)
    """the last update's losses and Q value"""
    wall_s: float = 0.0
    """training time so far, over every session of the run"""


def buffer_capacity(config: TD3Config) -> int:
    """Transitions the replay keeps: buffer_size, or every transition of a shorter run (its
    last collection step may pass total_steps by up to num_envs − 1)."""
    return min(config.buffer_size, config.total_steps + config.num_envs - 1)


def start(config: TD3Config, env, mirror: tuple[np.ndarray, np.ndarray] | None = None,
          initial: str | Path | None = None) -> Loop:
    """A fresh training state: seeded networks and streams, an empty replay, the env reset."""
    torch.manual_seed(config.seed)
    torch.set_num_threads(config.torch_threads)
    rng = np.random.default_rng(config.seed)
    venv = env if hasattr(env, "num_envs") else SingleAsBatch(env)
    n = venv.num_envs
    if n != config.num_envs:
        raise ValueError(f"config.num_envs is {config.num_envs} but the env has {n}")
    autoreset_mode(venv)
    space = venv.single_action_space
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    obs, _ = venv.reset(seed=config.seed)
    obs = np.asarray(obs, np.float32)
    state = make_state(config, obs.shape[1], low, high, mirror)
    buffer = ReplayBuffer(buffer_capacity(config), obs.shape[1], len(low))
    stats = RunningMeanStd(obs.shape[1]) if config.normalize_observations else None
    if initial is not None:
        saved_stats = warm_start(state, initial)
        stats = saved_stats if stats is not None and saved_stats is not None else stats
    return Loop(config, venv, state, buffer, stats, rng, obs, initial is not None, np.ones(n, bool),
                np.zeros(n), np.zeros(n, np.int64))


def train(config: TD3Config, env, callback: Callable[[Progress], bool | None] | None = None,
          mirror: tuple[np.ndarray, np.ndarray] | None = None,
          initial: str | Path | None = None) -> TrainResult:
    """Train from scratch, or from the checkpoint `initial` (fine-tuning: `warm_start`);
    reproducible from config.seed. A callback returning True stops early.

    `env` is a Gymnasium env or a batched one (attribute `num_envs`, arrays [N, ...], finished
    episodes reset by the env itself, Gymnasium's SAME_STEP or NEXT_STEP convention). From a
    checkpoint, the first `learning_starts` steps are collected by its actor with exploration
    noise rather than by uniform random actions, which would only crash a flying policy."""
    return run(start(config, env, mirror, initial), callback)


def run(loop: Loop, callback: Callable[[Progress], bool | None] | None = None) -> TrainResult:
    """Collect and learn until loop.steps reaches loop.config.total_steps or the callback
    returns True; `loop` is left at the step reached, ready to go on."""
    config, venv, state, buffer, stats, rng = (loop.config, loop.env, loop.state, loop.buffer, loop.stats,
                                               loop.rng)
    torch.set_num_threads(config.torch_threads)
    n, mode = venv.num_envs, autoreset_mode(venv)
    space = venv.single_action_space
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    half_range = (high - low) / 2
    begin, wall_before = time.perf_counter(), loop.wall_s
    while loop.steps < config.total_steps:
        obs, valid = loop.obs, loop.valid
        if loop.steps < config.learning_starts and not loop.warm:
            actions = rng.uniform(low, high, (n, len(low))).astype(np.float32)
        else:
            with torch.no_grad():
                actions = state.actor(torch.from_numpy(obs)).numpy()
            noise = rng.normal(0.0, config.exploration_noise, actions.shape) * half_range
            actions = np.clip(actions + noise, low, high).astype(np.float32)
        next_obs, rewards, terminated, truncated, info = venv.step(actions)
        next_obs = np.asarray(next_obs, np.float32)
        rewards, terminated = np.asarray(rewards, np.float64), np.asarray(terminated, bool)
        done = terminated | np.asarray(truncated, bool)
        final_obs = next_obs
        if mode == "same_step" and done.any():
            if "final_obs" not in info:
                raise ValueError("a batched env that resets in the same step must give info['final_obs']")
            final_obs = next_obs.copy()
            final_obs[done] = np.stack([np.asarray(o, np.float32) for o in info["final_obs"][done]])
        n_new = int(valid.sum())
        if n_new:
            buffer.add(obs[valid], actions[valid], rewards[valid], final_obs[valid], terminated[valid])
            if stats is not None:
                stats.update(obs[valid])
        loop.step_rewards.append(np.where(valid, rewards, np.nan).astype(np.float32))
        loop.ep_return += np.where(valid, rewards, 0.0)
        loop.ep_length += valid
        loop.steps += n_new
        for i in np.flatnonzero(done & valid):
            loop.returns.append(float(loop.ep_return[i]))
            loop.lengths.append(int(loop.ep_length[i]))
            loop.end_steps.append(loop.steps)
            loop.ep_return[i], loop.ep_length[i] = 0.0, 0
        loop.valid = ~done if mode == "next_step" else valid
        loop.obs = next_obs

        if loop.steps >= config.learning_starts:
            loop.owed += config.updates_per_step * n_new
            if loop.owed >= 1 and stats is not None:
                set_obs_stats(state, stats)
            while loop.owed >= 1:
                loop.metrics = update(state, buffer.sample(rng, config.batch_size))
                loop.owed -= 1
        loop.wall_s = wall_before + time.perf_counter() - begin
        if callback is not None and callback(Progress(loop.steps, loop.returns, loop.metrics, state, loop)):
            break
    return result(loop)


def result(loop: Loop) -> TrainResult:
    """The record of the run so far."""
    n = loop.config.num_envs
    return TrainResult(loop.config, loop.state, loop.stats, np.array(loop.returns),
                       np.array(loop.lengths, np.int64), np.array(loop.end_steps, np.int64),
                       np.array(loop.step_rewards).reshape(-1, n), loop.steps, loop.wall_s)


# --- checkpoints ---------------------------------------------------------------------------------

CHECKPOINT_FORMAT = "quadrl-td3-checkpoint/1"


@dataclass
class Checkpoint:
    config: TD3Config
    actor: Actor
    critic: Critics
    obs_stats: RunningMeanStd | None
    env_steps: int
    metadata: dict[str, Any]
    """what the trainer recorded about the task (obs_layout, vehicle_sha256, …)"""


def save_checkpoint(path: str | Path, state: TD3State, *, obs_stats: RunningMeanStd | None = None,
                    env_steps: int = 0, metadata: dict[str, Any] | None = None) -> Path:
    """torch.save the networks, config, observation statistics and task metadata."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    low = (state.actor.action_bias - state.actor.action_scale).tolist()
    high = (state.actor.action_bias + state.actor.action_scale).tolist()
    norm = None if obs_stats is None else {
        "mean": obs_stats.mean.tolist(), "var": obs_stats.var.tolist(), "count": int(obs_stats.count)}
    torch.save({"format": CHECKPOINT_FORMAT, "config": asdict(state.config),
                "obs_dim": int(state.actor.obs_mean.shape[0]), "action_low": low, "action_high": high,
                "actor": state.actor.state_dict(), "critic": state.critic.state_dict(),
                "actor_target": state.actor_target.state_dict(),
                "critic_target": state.critic_target.state_dict(), "obs_stats": norm,
                "env_steps": int(env_steps), "n_updates": state.n_updates,
                "mirror": None if (maps := state.actor.mirror_maps()) is None else [m.tolist() for m in maps],
                "metadata": dict(metadata or {})}, path)
    return path


CHECKPOINT_KEYS = ("config", "obs_dim", "action_low", "action_high", "actor", "actor_target", "critic",
                   "critic_target", "obs_stats", "env_steps", "metadata")


def what_it_is(path: Path) -> str:
    """What a file that is no checkpoint seems to be, and what to do with it (for messages)."""
    with open(path, "rb") as f:
        head = f.read(64)
    if path.suffix == ".onnx" or b"onnx" in head.lower() or b"pytorch" in head.lower():
        looks = "an ONNX model: `quad export-policy --upgrade OLD.onnx --out NEW.onnx` rewrites one"
    elif path.suffix.lower() in (".csv", ".ulg") or head.startswith(b"ULog"):
        looks = "a flight log: `quad replay`, `quad discrepancy` or `quad view` read those"
    else:
        looks = "no file quadrl writes"
    return (f" (a checkpoint is the .pt file `quad train` writes, DIR/final.pt or "
            f"DIR/checkpoints/step_N.pt; this looks like {looks})")


def read_checkpoint_file(path: str | Path) -> dict[str, Any]:
    """A checkpoint file's contents, checked for the keys this module writes. A file that is
    not one (an ONNX model, a CSV, a truncated save) is a ValueError naming it, not
    torch's unpickling error; a missing file stays FileNotFoundError."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder, not a checkpoint file")
    try:
        data = torch.load(path, weights_only=True)
    except FileNotFoundError:
        raise
    except Exception:    # pickle, zip and EOF errors of every kind: the file is not ours
        raise ValueError(f"{path}: not a training checkpoint{what_it_is(path)}") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a {CHECKPOINT_FORMAT} file{what_it_is(path)}")
    missing = [key for key in CHECKPOINT_KEYS if key not in data]
    if missing:
        raise ValueError(f"{path}: the checkpoint lacks {', '.join(missing)}")
    if not isinstance(data["metadata"], dict) or not isinstance(data["config"], dict):
        raise ValueError(f"{path}: the checkpoint's metadata and config must be mappings")
    return data


def warm_start(state: TD3State, path: str | Path) -> RunningMeanStd | None:
    """Copy a checkpoint's actor, critics and both targets into `state` (its optimisers stay
    fresh); returns its observation statistics. ValueError names a network that does not fit."""
    data = read_checkpoint_file(path)
    for name in ("actor", "actor_target", "critic", "critic_target"):
        try:
            getattr(state, name).load_state_dict(data[name])
        except RuntimeError as error:
            first = str(error).strip().splitlines()[-1].strip()
            raise ValueError(f"{path}: its {name} does not fit this run's network ({first})") from None
    return saved_obs_stats(data)


def saved_obs_stats(data: dict[str, Any]) -> RunningMeanStd | None:
    """The observation statistics of a loaded checkpoint file, if it has them."""
    if data["obs_stats"] is None:
        return None
    stats = RunningMeanStd(data["obs_dim"])
    stats.mean, stats.var = np.array(data["obs_stats"]["mean"]), np.array(data["obs_stats"]["var"])
    stats.count = data["obs_stats"]["count"]
    return stats


def load_checkpoint(path: str | Path, averaged: bool = False) -> Checkpoint:
    """The networks (eval mode), config, statistics and metadata of a saved checkpoint.

    `averaged`: the actor is the target actor, the Polyak average (τ) of the trained one over
    its last ≈1/τ updates — the same network, with the update-to-update noise averaged out."""
    data = read_checkpoint_file(path)
    try:
        config = config_from_dict(data["config"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{path}: the checkpoint's config is not a TD3Config ({exc})") from None
    low, high = np.array(data["action_low"]), np.array(data["action_high"])
    norm = config.normalize_observations
    mirror = data.get("mirror")
    mirror = None if mirror is None else tuple(np.array(m, np.float32) for m in mirror)
    actor = Actor(data["obs_dim"], low, high, config.actor_hidden, norm, mirror)
    actor.load_state_dict(data["actor_target" if averaged else "actor"])
    critic = Critics(data["obs_dim"], len(low), config.critic_hidden, 2 if config.clipped_double_q else 1,
                     norm)
    critic.load_state_dict(data["critic"])
    return Checkpoint(config, actor.eval(), critic.eval(), saved_obs_stats(data), data["env_steps"],
                      data["metadata"])


# --- the training state of a resumable run -------------------------------------------------------

RESUME_FORMAT = "quadrl-td3-resume/1"
"""What `save_loop` writes: all of a `Loop`, for a run that goes on where it stopped. Checkpoints
(CHECKPOINT_FORMAT) stay small: networks, config and metadata."""

NETWORKS = ("actor", "actor_target", "critic", "critic_target")
REPLAY = ("obs", "actions", "rewards", "next_obs", "terminated")
LOOP_FIELDS = ("obs", "warm", "valid", "ep_return", "ep_length", "returns", "lengths", "end_steps", "steps",
               "owed", "metrics", "wall_s")
"""The Loop fields saved as they are (the rest are rebuilt from their own entries)."""


def save_loop(path: str | Path, loop: Loop, extra: dict[str, Any] | None = None) -> Path:
    """torch.save everything `run` reads and changes: networks, targets, optimisers, update
    count, replay, observation statistics, the torch RNGs (global and the smoothing noise's),
    the numpy generator, the environment (pickled whole, its vehicles' random streams with
    it) and the record so far; `extra` is the caller's own state. Written to a temporary file
    and renamed over `path`, so an interruption leaves the previous file whole."""
    path = Path(path)
    state, buffer = loop.state, loop.buffer
    mirror = state.actor.mirror_maps()
    data = {"format": RESUME_FORMAT, "config": asdict(loop.config),
            "obs_dim": int(state.actor.obs_mean.shape[0]),
            "action_low": (state.actor.action_bias - state.actor.action_scale).numpy().copy(),
            "action_high": (state.actor.action_bias + state.actor.action_scale).numpy().copy(),
            "mirror": mirror, "networks": {name: getattr(state, name).state_dict() for name in NETWORKS},
            "optimisers": {"actor": state.actor_opt.state_dict(), "critic": state.critic_opt.state_dict()},
            "n_updates": state.n_updates, "generator": state.generator.get_state(),
            "torch_rng": torch.get_rng_state(), "rng": loop.rng, "env": loop.env,
            "replay": {"capacity": buffer.capacity, "pos": buffer.pos,
                       **{name: getattr(buffer, name)[:buffer.size].copy() for name in REPLAY}},
            "obs_stats": None if loop.stats is None else {"mean": loop.stats.mean, "var": loop.stats.var,
                                                         "count": loop.stats.count},
            "loop": {name: getattr(loop, name) for name in LOOP_FIELDS},
            "step_rewards": np.array(loop.step_rewards, np.float32).reshape(-1, loop.config.num_envs),
            "extra": dict(extra or {})}
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    try:
        torch.save(data, partial)
    except (AttributeError, TypeError, pickle.PicklingError) as exc:
        partial.unlink(missing_ok=True)
        raise ValueError(f"{path}: the environment cannot be pickled ({exc}), so its state cannot be "
                         f"saved") from None
    partial.replace(path)
    return path


def read_loop_file(path: str | Path) -> dict[str, Any]:
    """A `save_loop` file's contents. It holds pickled Python objects (the environment), so
    read only files your own runs wrote. Not one of ours: ValueError naming it."""
    path = Path(path)
    try:
        data = torch.load(path, weights_only=False)
    except FileNotFoundError:
        raise
    except Exception as exc:    # pickle, zip and EOF errors of every kind
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path}: not a training state torch can read ({reason[:200]})") from None
    if not isinstance(data, dict) or data.get("format") != RESUME_FORMAT:
        found = data.get("format") if isinstance(data, dict) else None
        raise ValueError(f"{path}: not a {RESUME_FORMAT} file" + (f" (it is {found})" if found else ""))
    return data


def restore_loop(data: dict[str, Any], total_steps: int | None = None) -> Loop:
    """The Loop of a `read_loop_file` result, ready for `run`; `total_steps` extends the run
    (the replay grows to the longer run's capacity, keeping its transitions in order)."""
    config = config_from_dict(data["config"])
    if total_steps is not None:
        config = replace(config, total_steps=total_steps)
    mirror = data["mirror"]
    state = make_state(config, data["obs_dim"], data["action_low"], data["action_high"],
                       None if mirror is None else tuple(mirror))
    for name in NETWORKS:
        getattr(state, name).load_state_dict(data["networks"][name])
    state.actor_opt.load_state_dict(data["optimisers"]["actor"])
    state.critic_opt.load_state_dict(data["optimisers"]["critic"])
    state.n_updates = data["n_updates"]
    state.generator.set_state(data["generator"])
    torch.set_rng_state(data["torch_rng"])      # after make_state, whose initialisation drew from it
    return Loop(config, data["env"], state, restore_replay(data["replay"], buffer_capacity(config)),
                saved_obs_stats(data), data["rng"], step_rewards=list(data["step_rewards"]),
                **{name: data["loop"][name] for name in LOOP_FIELDS})


def restore_replay(saved: dict[str, Any], capacity: int) -> ReplayBuffer:
    """A saved replay in a buffer of at least its capacity. A grown buffer had not wrapped (a
    shorter run keeps all of its transitions), so its transitions stay in order."""
    capacity = max(capacity, saved["capacity"])
    size = len(saved["rewards"])
    if capacity > saved["capacity"] and size == saved["capacity"] and saved["pos"] != 0:
        raise ValueError("a replay that has wrapped around cannot grow")
    buffer = ReplayBuffer(capacity, saved["obs"].shape[1], saved["actions"].shape[1])
    for name in REPLAY:
        getattr(buffer, name)[:size] = saved[name]
    buffer.size = size
    buffer.pos = saved["pos"] if capacity == saved["capacity"] else size % capacity
    return buffer


def config_from_dict(raw: dict[str, Any]) -> TD3Config:
    """A TD3Config from its asdict form (lists back to tuples)."""
    return TD3Config(**{**raw, "actor_hidden": tuple(raw["actor_hidden"]),
                        "critic_hidden": tuple(raw["critic_hidden"])})
