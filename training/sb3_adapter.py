"""Stable-Baselines3's TD3 beside ours: the same recipe in SB3's terms, and its networks as our checkpoint.

The external check trains SB3's TD3 (a dev dependency) on the same tasks as
`training.td3`, and scores both with the same export and evaluation code. Two pieces:

- `sb3_kwargs(config, num_envs)`: a `TD3Config` as SB3 TD3 constructor arguments. What
  SB3 cannot express is refused by `sb3_compatible` with the reason, so a comparison says
  what it left out (SB3 has one learning rate for actor and critics, no mirror-symmetric
  actor, and normalises observations only through a VecNormalize wrapper).
- `SB3VecEnv(QuadVectorEnv(...))`: our batched environment in SB3's VecEnv API, so that
  SB3 collects from the batched simulator as ours does and a comparison measures the
  algorithms, not the collection (a DummyVecEnv of 16 QuadEnv steps one vehicle at a time).
- `sb3_state(model, config)`: SB3's actor, critics and their targets copied into a
  `training.td3.TD3State`, so `save_checkpoint` → `export_policy` → `quad evaluate` treat an
  SB3 policy exactly as one of ours. SB3's actor is Linear/ReLU…/Linear/tanh on the raw
  observation, unscaled to the action space, as `td3.Actor`; its critics are MLPs on
  [observation, action] as `td3.Critics` (weights transposed and stacked).

Fractional updates per step become SB3's `train_freq` × `gradient_steps`: 0.25 updates
per transition over 16 envs is 4 gradient steps after every vector step, 0.1 over 16 is
8 every 5 vector steps.
"""

from __future__ import annotations

from dataclasses import replace
from fractions import Fraction
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecEnv

from training.td3 import TD3Config, TD3State, make_state

MAX_TRAIN_FREQ = 100
"""Vector steps between SB3 training rounds searched for an integral number of gradient steps."""


def sb3_compatible(config: TD3Config) -> tuple[TD3Config, list[str]]:
    """`config` with what SB3's TD3 cannot do switched off, and one line per change."""
    changes, dropped = {}, []
    if config.actor_lr != config.critic_lr:
        changes["critic_lr"] = config.actor_lr
        dropped.append(f"critic_lr {config.critic_lr:g} → {config.actor_lr:g} (SB3 has one learning rate)")
    if config.mirror_symmetry:
        changes["mirror_symmetry"] = False
        dropped.append("mirror_symmetry off (SB3 has no mirror-symmetric actor)")
    if config.normalize_observations:
        changes["normalize_observations"] = False
        dropped.append("normalize_observations off (SB3 normalises only through VecNormalize)")
    return replace(config, **changes), dropped


def update_schedule(updates_per_step: float, num_envs: int) -> tuple[int, int]:
    """(train_freq in vector steps, gradient_steps) giving `updates_per_step` per transition."""
    per_vector_step = Fraction(updates_per_step).limit_denominator(MAX_TRAIN_FREQ) * num_envs
    if per_vector_step <= 0:
        raise ValueError(f"updates_per_step must be positive, got {updates_per_step}")
    freq = per_vector_step.denominator
    if freq > MAX_TRAIN_FREQ:
        raise ValueError(f"updates_per_step {updates_per_step} over {num_envs} envs needs a train_freq "
                         f"above {MAX_TRAIN_FREQ}")
    return freq, int(per_vector_step * freq)


def sb3_kwargs(config: TD3Config, num_envs: int = 1) -> dict[str, Any]:
    """SB3 `TD3(...)` keyword arguments (all but policy and env) for `config` over `num_envs` envs."""
    _, dropped = sb3_compatible(config)
    if dropped:
        raise ValueError("SB3's TD3 cannot express: " + "; ".join(dropped) + " (use sb3_compatible)")
    if config.actor_hidden != config.critic_hidden:
        net_arch: Any = {"pi": list(config.actor_hidden), "qf": list(config.critic_hidden)}
    else:
        net_arch = list(config.actor_hidden)
    freq, gradient_steps = update_schedule(config.updates_per_step, num_envs)
    return {
        "learning_rate": config.actor_lr,
        "buffer_size": min(config.buffer_size, config.total_steps),
        "learning_starts": config.learning_starts,
        "batch_size": config.batch_size,
        "tau": config.tau,
        "gamma": config.gamma,
        "train_freq": (freq, "step"),
        "gradient_steps": gradient_steps,
        "policy_delay": config.policy_delay if config.delayed_updates else 1,
        "target_policy_noise": config.target_noise if config.target_smoothing else 0.0,
        "target_noise_clip": config.target_noise_clip,
        "policy_kwargs": {"net_arch": net_arch, "n_critics": 2 if config.clipped_double_q else 1},
        "seed": config.seed,
        "device": "cpu",
    }


def silent_logger():
    """An SB3 logger that writes nowhere: with verbose 0 and no log folder, `learn()` would
    create a new /tmp/SB3-<date> folder on every call and leave it behind."""
    from stable_baselines3.common.logger import Logger

    return Logger(folder=None, output_formats=[])


def exploration_noise(config: TD3Config, act_dim: int):
    """SB3's Gaussian action noise of `config` (SB3 adds it in [-1, 1] units, as ours)."""
    return NormalActionNoise(np.zeros(act_dim), np.full(act_dim, config.exploration_noise))


class SB3VecEnv(VecEnv):
    """A Gymnasium vector env that resets in the same step (training.vector.QuadVectorEnv) as
    an SB3 VecEnv: done episodes' last observations in info["terminal_observation"],
    truncations flagged "TimeLimit.truncated" (SB3 bootstraps them), seeds from `seed()`."""

    def __init__(self, env):
        self.env = env
        self._actions: np.ndarray | None = None
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self):
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, _ = self.env.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        return np.asarray(obs, np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": bool(truncated[i] and not terminated[i])}
                                       for i in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = np.asarray(info["final_obs"][i], np.float32)
        return np.asarray(obs, np.float32), np.asarray(reward, np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The batched env's attribute, once per requested vehicle (they share one env)."""
        return [getattr(self.env, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        if len(self._indices(indices)) != self.num_envs:
            raise ValueError(f"set_attr {attr_name!r}: the vehicles share one env; set it for all or none")
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise NotImplementedError(f"env_method {method_name!r}: the vehicles share one batched env")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))


def linear_layers(module: torch.nn.Module) -> list[torch.nn.Linear]:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def copy_actor(sb3_actor, actor) -> None:
    """SB3 actor (`.mu`) weights into a td3.Actor of the same widths."""
    source, target = linear_layers(sb3_actor.mu), linear_layers(actor.net)
    if [tuple(s.weight.shape) for s in source] != [tuple(t.weight.shape) for t in target]:
        raise ValueError(f"SB3 actor layers {[tuple(s.weight.shape) for s in source]} differ from "
                         f"{[tuple(t.weight.shape) for t in target]}")
    with torch.no_grad():
        for s, t in zip(source, target):
            t.weight.copy_(s.weight)
            t.bias.copy_(s.bias)


def copy_critics(sb3_critic, critics) -> None:
    """SB3 critic (`.q_networks`) weights into a td3.Critics: layer i of member k is
    weights[i][k] = Wᵀ, biases[i][k] = b."""
    nets = [linear_layers(q) for q in sb3_critic.q_networks]
    if len(nets) != critics.weights[0].shape[0]:
        raise ValueError(f"SB3 has {len(nets)} critics, the config {critics.weights[0].shape[0]}")
    with torch.no_grad():
        for k, layers in enumerate(nets):
            if len(layers) != len(critics.weights):
                raise ValueError(f"SB3 critic {k} has {len(layers)} layers, ours {len(critics.weights)}")
            for i, layer in enumerate(layers):
                critics.weights[i][k].copy_(layer.weight.mT)
                critics.biases[i][k].copy_(layer.bias[None])


def sb3_state(model, config: TD3Config) -> TD3State:
    """SB3 TD3 `model`'s networks in a TD3State of `config` (its widths, critics, seed).

    SB3's critics see actions scaled to [-1, 1]; ours see the env's units, so the copy is
    exact only for a [-1, 1] action space (the quadcopter's), and refused otherwise."""
    space = model.action_space
    low, high = np.asarray(space.low, np.float32), np.asarray(space.high, np.float32)
    if not (np.all(low == -1.0) and np.all(high == 1.0)):
        raise ValueError(f"action space {low.tolist()} … {high.tolist()}: SB3's critics see [-1, 1] "
                         f"actions, ours the env's, so only a [-1, 1] action space converts")
    obs_dim = int(np.prod(model.observation_space.shape))
    plain = replace(config, mirror_symmetry=False, normalize_observations=False)
    with torch.random.fork_rng():   # make_state's initialisation must not move SB3's torch stream
        state = make_state(plain, obs_dim, low, high)
    policy = model.policy
    copy_actor(policy.actor, state.actor)
    copy_actor(policy.actor_target, state.actor_target)
    copy_critics(policy.critic, state.critic)
    copy_critics(policy.critic_target, state.critic_target)
    state.n_updates = int(model._n_updates)
    return state
