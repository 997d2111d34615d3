"""Named TD3 recipes: `thesis` (SPEC §7 exactly) and `fast` (for a 2-core CPU).

`fast` follows "Learning to Fly in Seconds" (Eschmann et al. 2023: TD3 with 64-64
networks, about 0.1 gradient steps per environment step over vectorised collection,
3·10⁵ steps in 18 s): small networks make an update cheap (≈2 ms at batch 256 on this
project's machine against ≈14 ms for 400-300), and fewer updates per step spend the
time on collection, which the batched simulator does fast. On Pendulum-v1, 0.25
updates per step learnt in 3·10⁴ steps where 0.125 (at batch 512) did not
(docs/training.md). DDPG of either: `training.td3.ddpg_config(PRESETS[name])`.
"""

from __future__ import annotations

from training.td3 import TD3Config

thesis = TD3Config(
    actor_hidden=(400, 300), critic_hidden=(400, 300), actor_lr=7e-4, critic_lr=7e-4, gamma=0.99,
    tau=0.005, batch_size=256, buffer_size=1_000_000, exploration_noise=0.2, target_noise=0.2,
    target_noise_clip=0.5, policy_delay=2, updates_per_step=1.0, learning_starts=10_000, num_envs=1,
    total_steps=1_000_000,
)
"""SPEC §7; learning_starts (not in the thesis) is ours."""

fast = TD3Config(
    actor_hidden=(64, 64), critic_hidden=(64, 64), actor_lr=1e-3, critic_lr=1e-3, gamma=0.99,
    tau=0.005, batch_size=256, buffer_size=1_000_000, target_noise=0.2,
    target_noise_clip=0.5, policy_delay=2, updates_per_step=0.25, learning_starts=5_000, num_envs=16,
    total_steps=300_000, exploration_noise=0.1, mirror_symmetry=True,
)
"""Small networks, a quarter of an update per step, 16 environments collected at once, half
the thesis' exploration noise, and a mirror-symmetric actor (training.symmetry)."""

PRESETS: dict[str, TD3Config] = {"thesis": thesis, "fast": fast}
