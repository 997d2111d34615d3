"""Training speed: wall-clock of `quad train hover --preset fast` to the hover target, and of
the position task for a fixed budget.

Hover: the environment and configuration of the bundled hover command, `quad train hover
--preset fast --seed S --updates-per-step 0.5` (training.run.build), trained by
`training.td3.train` and evaluated every `--eval-every` environment steps through the
artifact path (checkpoint → ONNX → onnxruntime) with the hover protocol of
training/evaluate.py (100 episodes of 1200 steps from ±80°); the clock stops at the
training target (success ≥ 99 %, mean rise time ≤ 1.0 s). Seconds are training only, evaluations
excluded (the race harness of bench/sb3_hover.py). Several seeds, one after the other; the
median is the figure.

Position: the fast preset for `--position-steps` (default 60,000) environment steps, speed
only — the bundled position target is not reached by this recipe (docs/results.md).

Run with no arguments (one seed, about two minutes on an idle 2-core machine); `--json OUT`
writes SPEC §14's `hover_seconds`, `hover_env_steps`, `position_seconds`,
`position_env_steps`, plus per-seed figures.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
import torch
from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script
from sb3_hover import Race, run_ours, warm_up

from training.run import RunOptions, build, mirror_maps
from training.td3 import train

HOVER_UPDATES_PER_STEP = 0.5
"""The bundled hover command's `--updates-per-step` (README): the recipe whose 5 of 5 seeds
reach the target; the preset's own 0.25 reaches it on fewer."""


def hover_to_target(seed: int, cap_steps: int, every: int, episodes: int, updates_per_step: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="train_time_") as workdir:
        race = Race(every, episodes, float("inf"), Path(workdir), {}, log=lambda line: None)
        return run_ours("fast", seed, cap_steps, race, updates_per_step=updates_per_step)


def position_budget(steps: int, seed: int) -> dict:
    env, config, metadata = build(RunOptions(task="position", reward="type2", preset="fast", steps=steps,
                                             seed=seed))
    result = train(config, env, None, mirror_maps(config, metadata))
    return {"seconds": result.wall_s, "env_steps": result.env_steps,
            "steps_per_s": result.env_steps / result.wall_s}


def main() -> None:
    parser = bench_parser(__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="hover seeds (default: 0)")
    parser.add_argument("--cap-steps", type=int, default=150_000,
                        help="hover: environment steps at most (default: 150000, the hover training budget)")
    parser.add_argument("--eval-every", type=int, default=12_500,
                        help="hover: environment steps between evaluations (default: 12500)")
    parser.add_argument("--episodes", type=int, default=100, help="hover: evaluation episodes (default: 100)")
    parser.add_argument("--updates-per-step", type=float, default=HOVER_UPDATES_PER_STEP,
                        help="hover: gradient steps per environment step (default: "
                             f"{HOVER_UPDATES_PER_STEP}, the bundled hover command's)")
    parser.add_argument("--position-steps", type=int, default=60_000,
                        help="position: environment steps of the speed run (default: 60000)")
    args = parser.parse_args()
    print(f"train_time: preset fast, hover at {args.updates_per_step} updates per step; {cpu_name()}, "
          f"{os.cpu_count()} cores, torch {torch.__version__.split('+')[0]}, one thread")
    warm_up()
    figures: dict[str, float | None] = {}
    print(f"{'hover seed':<12}{'steps to target':>16}{'seconds':>9}{'final success':>15}{'rise [s]':>10}")
    rows = []
    for seed in args.seeds:
        row = hover_to_target(seed, args.cap_steps, args.eval_every, args.episodes, args.updates_per_step)
        rows.append(row)
        steps, secs = row["steps_to_target"], row["seconds_to_target"]
        print(f"{seed:<12}{'not reached' if steps is None else f'{steps:,}':>16}"
              f"{'-' if secs is None else f'{secs:.1f}':>9}{row['final_success_rate']:>15.0%}"
              f"{row['final_rise_time_s'] or float('nan'):>10.2f}")
        for key in ("steps_to_target", "seconds_to_target", "final_success_rate", "final_rise_time_s"):
            figures[f"hover_seed{seed}_{key}"] = row[key]
    hits = [r for r in rows if r["steps_to_target"] is not None]
    figures["hover_seeds_reaching_target"] = len(hits)
    figures["hover_seconds"] = float(np.median([r["seconds_to_target"] for r in hits])) if hits else None
    figures["hover_env_steps"] = float(np.median([r["steps_to_target"] for r in hits])) if hits else None
    secs, steps = (figures[k] or float("nan") for k in ("hover_seconds", "hover_env_steps"))
    print(f"hover: {len(hits)}/{len(rows)} seeds reach the target; median {secs:.1f} s, {steps:,.0f} steps "
          f"(goal ≤ 120 s)")
    pos = position_budget(args.position_steps, args.seeds[0])
    figures.update({f"position_{k}": v for k, v in pos.items()})
    print(f"position (type2, speed only): {pos['env_steps']:,} steps in {pos['seconds']:.1f} s "
          f"({pos['steps_per_s']:,.0f} steps/s)")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
