"""External check: our TD3 on Gymnasium's Pendulum-v1 within 2·10⁴ environment steps.

The target is a mean return ≥ −200 within 2·10⁴ steps; the RL Zoo's TD3 reference is
−152 ± 90 at 2·10⁴ steps (rl-baselines3-zoo, benchmark.md). The recipe is `PENDULUM`
below, our own `training.td3` code with a configuration for this task (written out in
full, so that tuning the quadcopter presets does not move it); `--preset NAME` runs a
named preset of training.presets instead (its mirror symmetry off: it is the quadcopter's).

Each seed trains from scratch (`training.td3.train` on `num_envs` Pendulum-v1 in a
SAME_STEP SyncVectorEnv, one env without it), one after the other, one torch thread, then
the actor is evaluated deterministically (no exploration noise) over `--episodes` fresh
episodes seeded 10,000 + 100·seed + i. Wall and CPU time are the training alone (on a
shared machine the CPU time is the steadier figure).

Run with no arguments (5 seeds, about two minutes here); `--json OUT` also writes
`pendulum_return_median`, `pendulum_return_min`, `pendulum_seconds_median`,
`pendulum_cpu_seconds_median`,
`pendulum_steps`, `pendulum_seeds_reaching_target`, `pendulum_seeds`.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script

from training.presets import PRESETS
from training.td3 import Actor, TD3Config, train

ENV_ID = "Pendulum-v1"
TARGET_RETURN = -200.0
"""The target: mean evaluation return at least this within STEPS."""
STEPS = 20_000
EVAL_SEED_BASE = 10_000

PENDULUM = TD3Config(
    actor_hidden=(64, 64), critic_hidden=(64, 64), actor_lr=1e-3, critic_lr=1e-3, gamma=0.98,
    tau=0.005, batch_size=256, buffer_size=200_000, exploration_noise=0.1, target_noise=0.2,
    target_noise_clip=0.5, policy_delay=2, learning_starts=1_000, updates_per_step=0.5,
    normalize_observations=False, num_envs=4, total_steps=STEPS,
)
"""64-64 as `fast`; γ 0.98, exploration σ 0.1 and 1,000 random steps as the RL Zoo's TD3
Pendulum entry; half an update per transition over 4 envs (≈9,500 updates)."""


def make_env(num_envs: int, seed: int):
    """One Pendulum-v1, or `num_envs` in a SyncVectorEnv that resets in the same step."""
    if num_envs == 1:
        return gym.make(ENV_ID)
    return gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID) for _ in range(num_envs)],
                                    autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)


def evaluate(actor: Actor, episodes: int, seed: int) -> np.ndarray:
    """Undiscounted return of each deterministic episode (actor's own action, no noise)."""
    env = gym.make(ENV_ID)
    returns = np.zeros(episodes)
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_BASE + 100 * seed + i)
        done = False
        while not done:
            with torch.no_grad():
                action = actor(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            returns[i] += float(reward)
            done = terminated or truncated
    env.close()
    return returns


def config_for(preset: str | None, steps: int) -> TD3Config:
    """PENDULUM, or the named preset without the quadcopter's mirror symmetry."""
    base = PENDULUM if preset is None else PRESETS[preset]
    if getattr(base, "mirror_symmetry", False):
        base = replace(base, mirror_symmetry=False)
    return replace(base, total_steps=steps)


def run_seed(config: TD3Config, seed: int, episodes: int) -> dict[str, float]:
    config = replace(config, seed=seed)
    cpu = time.process_time()
    result = train(config, make_env(config.num_envs, seed))
    cpu = time.process_time() - cpu
    returns = evaluate(result.state.actor.eval(), episodes, seed)
    last = result.episode_returns[-10:]
    return {"seed": seed, "seconds": result.wall_s, "cpu_seconds": cpu, "env_steps": result.env_steps,
            "updates": result.state.n_updates, "train_return_last10": float(np.mean(last)),
            "eval_return": float(returns.mean()), "eval_return_std": float(returns.std())}


def summarise(rows: list[dict[str, float]], steps: int) -> dict[str, float]:
    """The flat JSON figures of a set of seeds."""
    returns = np.array([r["eval_return"] for r in rows])
    seconds = np.array([r["seconds"] for r in rows])
    cpu = np.array([r["cpu_seconds"] for r in rows])
    return {"pendulum_return_median": float(np.median(returns)), "pendulum_return_min": float(returns.min()),
            "pendulum_return_max": float(returns.max()), "pendulum_seconds_median": float(np.median(seconds)),
            "pendulum_seconds_max": float(seconds.max()),
            "pendulum_cpu_seconds_median": float(np.median(cpu)), "pendulum_steps": steps,
            "pendulum_seeds": len(rows),
            "pendulum_seeds_reaching_target": int((returns >= TARGET_RETURN).sum()),
            "pendulum_target_return": TARGET_RETURN}


def main() -> None:
    parser = bench_parser(__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4],
                        help="seeds to train, one after the other (default: 0 1 2 3 4)")
    parser.add_argument("--steps", type=int, default=STEPS,
                        help=f"environment steps per seed, summed over the envs (default: {STEPS})")
    parser.add_argument("--episodes", type=int, default=10,
                        help="deterministic evaluation episodes per seed (default: 10)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None,
                        help="train a named preset instead of the PENDULUM recipe")
    args = parser.parse_args()
    config = config_for(args.preset, args.steps)
    name = args.preset or "PENDULUM"
    print(f"pendulum: {name} ({'-'.join(map(str, config.actor_hidden))}, {config.num_envs} envs, "
          f"{config.updates_per_step:g} updates/step, γ {config.gamma:g}, σ {config.exploration_noise:g}), "
          f"{args.steps:,} steps; {cpu_name()}, {os.cpu_count()} cores, "
          f"torch {torch.__version__.split('+')[0]}, one thread")
    print(f"{'seed':>4}{'wall s':>9}{'cpu s':>8}{'updates':>9}{'train, last 10':>16}{'eval return':>13}"
          f"{'± std':>8}")
    rows = []
    for seed in args.seeds:
        row = run_seed(config, seed, args.episodes)
        rows.append(row)
        print(f"{seed:>4}{row['seconds']:>9.1f}{row['cpu_seconds']:>8.1f}{row['updates']:>9,}"
              f"{row['train_return_last10']:>16.1f}"
              f"{row['eval_return']:>13.1f}{row['eval_return_std']:>8.1f}", flush=True)
    figures = summarise(rows, args.steps)
    print(f"median {figures['pendulum_return_median']:.1f} (worst {figures['pendulum_return_min']:.1f}); "
          f"{figures['pendulum_seeds_reaching_target']} of {len(rows)} seeds ≥ {TARGET_RETURN:g}; "
          f"median wall {figures['pendulum_seconds_median']:.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
