"""Training speed: wall-clock of the `fast` preset on hover and on position, fixed budgets.

The same environment and configuration as `quad train TASK --preset fast --seed 0`
(training.run.build), timed around `training.td3.train` alone (no files written):
16 vehicles in one QuadVectorEnv, 64-64 networks, a quarter of an update per step, one
torch thread. The budget is fixed (default 60,000 environment steps per task) so the
whole script runs in about a minute and a half on this project's 2-core machine.

It measures speed, not the quality of the final policy: at this budget neither task is
learnt (the thesis trained hover for 6.1·10⁵ steps, position for 1.1·10⁶). The mean
return of the last 100 training episodes is printed beside the time only so that the
figure refers to training that does something; `quad evaluate` measures policies.

Run with no arguments; `--json OUT` also writes the figures as one flat JSON object
(SPEC §14: `hover_seconds`, `hover_env_steps`, `position_seconds`, `position_env_steps`,
plus `*_steps_per_s`, `*_updates`, `*_episodes`, `*_mean_return_100`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch
from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script

from training.run import RunOptions, build
from training.td3 import train

TASKS = (("hover", None), ("position", "type2"))


def measure(task: str, reward: str | None, steps: int, seed: int) -> dict[str, float]:
    env, config, _ = build(RunOptions(task=task, reward=reward, preset="fast", steps=steps, seed=seed))
    result = train(config, env)
    recent = result.episode_returns[-100:]
    return {"seconds": result.wall_s, "env_steps": result.env_steps,
            "steps_per_s": result.env_steps / result.wall_s, "updates": result.state.n_updates,
            "episodes": len(result.episode_returns),
            "mean_return_100": float(np.mean(recent)) if len(recent) else float("nan")}


def main() -> None:
    parser = bench_parser(__doc__)
    parser.add_argument("--steps", type=int, default=60_000,
                        help="environment steps per task (default: 60000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of both runs (default: 0)")
    args = parser.parse_args()
    print(f"train_time: preset fast, {args.steps:,} env steps per task, seed {args.seed}; "
          f"{cpu_name()}, {os.cpu_count()} cores, torch {torch.__version__.split('+')[0]}, one thread")
    print(f"{'task':<16}{'seconds':>9}{'env steps':>11}{'steps/s':>9}{'updates':>9}{'episodes':>10}"
          f"{'mean return, last 100':>23}")
    figures: dict[str, float] = {}
    for task, reward in TASKS:
        row = measure(task, reward, args.steps, args.seed)
        figures.update({f"{task}_{key}": value for key, value in row.items()})
        name = task + (f" ({reward})" if reward else "")
        print(f"{name:<16}{row['seconds']:>9.1f}{row['env_steps']:>11,}{row['steps_per_s']:>9,.0f}"
              f"{row['updates']:>9,}{row['episodes']:>10,}{row['mean_return_100']:>23.1f}")
    print("speed only: at this budget neither task is learnt; quad evaluate measures policies")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
