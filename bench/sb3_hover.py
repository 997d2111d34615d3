"""External check: our TD3 and Stable-Baselines3's side by side, steps and wall-clock to the hover target.

On `QuadHover-v0`, same machine, same seeds. Three implementations, one after
the other, one torch thread each:

- `ours`: `training.td3.train` on the environment and configuration of
  `quad train hover --preset PRESET --seed S` (training.run.build, the preset's mirror
  symmetry and everything else included);
- `ours-as-sb3`: ours at PRESET reduced to what SB3 can express (the `sb3-ours`
  configuration, e.g. without the mirror-symmetric actor): the two implementations at
  identical settings;
- `sb3-thesis`: SB3's TD3 at the thesis preset (SPEC §7: 400-300, lr 7e-4, batch 256,
  noise 0.2, target noise 0.2 clipped at 0.5, delay 2, τ 0.005, γ 0.99, one update per
  step on one env; 10,000 random steps first, as our thesis preset);
- `sb3-ours`: SB3's TD3 at PRESET as close as SB3 allows (same widths, rates, batch,
  noises and updates per transition; what SB3 cannot do is printed, see
  training.sb3_adapter.sb3_compatible), collecting from the same batched QuadVectorEnv
  as ours (training.sb3_adapter.SB3VecEnv), so the race is between the algorithms.

Every `--eval-every` environment steps the current actor goes through the artifact path
(save_checkpoint → export_policy → onnxruntime) and `training.evaluate`'s hover protocol
(`--episodes` episodes of 1200 steps from ±80°, evaluation seed 0 for every run); a run
stops at the hover target (success ≥ 99 %, mean rise time ≤ 1.0 s) or at a cap
(`--cap-steps`, or `--cap-seconds` of training CPU time: the wall-clock of a shared
machine depends on its neighbours). Seconds are training only, evaluations excluded,
wall-clock and CPU; the one-off import that torch's first optimiser triggers (≈3 s) is
done before any run so that no implementation is charged for it.

The default (seed 0; ours, sb3-ours and sb3-thesis; 30 CPU seconds of training each)
runs in about three minutes and shows only the start of the race; the full comparison
of docs/training.md: `--impls ours ours-as-sb3 sb3-ours --seeds 0 1 2 --cap-steps 150000
--cap-seconds 600`, then `--impls sb3-thesis --cap-seconds 600`. `--json OUT` writes flat figures:
`IMPL_steps_to_target_median`, `IMPL_seconds_to_target_median`,
`IMPL_seeds_reaching_target`, `IMPL_seeds`, and per seed `IMPL_seedS_steps_to_target`,
`_seconds_to_target`, `_cpu_seconds_to_target`, `_final_success_rate`,
`_final_rise_time_s`, `_final_steps`, `_train_seconds`, `_train_cpu_seconds` (IMPL: ours,
sb3_thesis, sb3_ours; null where the target was not reached within the cap).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script

from training import td3
from training.evaluate import hover_report, open_setup, run_hover
from training.export import export_policy
from training.presets import PRESETS
from training.run import RunOptions, build, mirror_maps, task_config, task_metadata
from training.tasks import QuadEnv
from training.validation import HOVER_TARGET_RISE_S, HOVER_TARGET_SUCCESS, hover_target_met
from training.vector import QuadVectorEnv

IMPLS = ("ours", "ours-as-sb3", "sb3-ours", "sb3-thesis")
DEFAULT_IMPLS = ("ours", "sb3-ours", "sb3-thesis")
EVAL_SEED = 0


@dataclass
class Race:
    """Periodic evaluation during one training run, and the clocks without it."""

    every: int
    episodes: int
    cap_seconds: float
    workdir: Path
    metadata: dict[str, Any]
    log: Callable[[str], None] = print
    history: list[dict[str, Any]] = field(default_factory=list)
    next_eval: int = 0
    eval_wall: float = 0.0
    eval_cpu: float = 0.0
    start_wall: float = 0.0
    start_cpu: float = 0.0
    stop_reason: str = ""

    def start(self) -> None:
        self.next_eval, self.start_wall, self.start_cpu = self.every, time.perf_counter(), time.process_time()

    def train_seconds(self) -> tuple[float, float]:
        return (time.perf_counter() - self.start_wall - self.eval_wall,
                time.process_time() - self.start_cpu - self.eval_cpu)

    def step(self, steps: int, write_checkpoint: Callable[[Path], Path]) -> bool:
        """Evaluate if due; True when the run should stop (target or time cap)."""
        if steps >= self.next_eval:
            while self.next_eval <= steps:
                self.next_eval += self.every
            if self.evaluate(steps, write_checkpoint):
                self.stop_reason = "target"
                return True
        if self.train_seconds()[1] >= self.cap_seconds:
            self.stop_reason = "cap_seconds"
            return True
        return False

    def evaluate(self, steps: int, write_checkpoint: Callable[[Path], Path]) -> bool:
        wall, cpu = self.train_seconds()
        clock, cpu_clock = time.perf_counter(), time.process_time()
        checkpoint = write_checkpoint(self.workdir / f"step_{steps}.pt")
        actor = export_policy(checkpoint, self.workdir / f"step_{steps}.onnx", {})
        report = hover_report(run_hover(open_setup("hover", actor), self.episodes, seed=EVAL_SEED))
        self.eval_wall += time.perf_counter() - clock
        self.eval_cpu += time.process_time() - cpu_clock
        row = {"steps": steps, "seconds": wall, "cpu_seconds": cpu, "success_rate": report["success_rate"],
               "rise_time_s": report["rise_time_s"], "never_settled": report["never_settled"],
               "reached": hover_target_met(report)}
        self.history.append(row)
        rise = "-" if row["rise_time_s"] is None else f"{row['rise_time_s']:.2f} s"
        self.log(f"    {steps:>8,} steps {wall:>7.1f} s: success {row['success_rate']:.0%}, rise {rise}, "
                 f"never settled {row['never_settled']}{'  TARGET' if row['reached'] else ''}")
        return row["reached"]

    def finish(self, steps: int, write_checkpoint: Callable[[Path], Path]) -> dict[str, Any]:
        """Evaluate the final actor if the last evaluation was earlier; the run's figures."""
        if not self.history or self.history[-1]["steps"] != steps:
            self.evaluate(steps, write_checkpoint)
        wall, cpu = self.train_seconds()
        first = next((row for row in self.history if row["reached"]), None)
        last = self.history[-1]
        return {"steps_to_target": None if first is None else first["steps"],
                "seconds_to_target": None if first is None else first["seconds"],
                "cpu_seconds_to_target": None if first is None else first["cpu_seconds"],
                "final_steps": steps, "final_success_rate": last["success_rate"],
                "final_rise_time_s": last["rise_time_s"], "train_seconds": wall, "train_cpu_seconds": cpu,
                "stop": self.stop_reason or "cap_steps", "evaluations": len(self.history)}


def run_ours(preset: str, seed: int, cap_steps: int, race: Race, as_sb3: bool = False,
             updates_per_step: float | None = None) -> dict[str, Any]:
    env, config, metadata = build(RunOptions(task="hover", preset=preset, seed=seed, steps=cap_steps,
                                             updates_per_step=updates_per_step))
    if as_sb3:
        from training.sb3_adapter import sb3_compatible

        config, dropped = sb3_compatible(config)
        for line in dropped:
            race.log(f"    as SB3: {line}")
    race.metadata = metadata

    def callback(progress: td3.Progress) -> bool:
        return race.step(progress.env_steps, lambda path: td3.save_checkpoint(
            path, progress.state, env_steps=progress.env_steps, metadata=metadata))

    race.start()
    result = td3.train(config, env, callback, mirror_maps(config, metadata))
    return race.finish(result.env_steps, lambda path: td3.save_checkpoint(
        path, result.state, obs_stats=result.obs_stats, env_steps=result.env_steps, metadata=metadata))


def base_config(impl: str, preset: str, updates_per_step: float | None = None) -> td3.TD3Config:
    """The recipe an implementation runs: the thesis preset for sb3-thesis, else `preset`
    with `updates_per_step` over it (None: the preset's)."""
    if impl == "sb3-thesis":
        return PRESETS["thesis"]
    base = PRESETS[preset]
    return base if updates_per_step is None else replace(base, updates_per_step=updates_per_step)


def sb3_config(impl: str, preset: str, seed: int, cap_steps: int,
               updates_per_step: float | None = None) -> tuple[td3.TD3Config, list[str]]:
    from training.sb3_adapter import sb3_compatible

    base = base_config(impl, preset, updates_per_step)
    return sb3_compatible(replace(base, seed=seed, total_steps=cap_steps))


def run_sb3(impl: str, preset: str, seed: int, cap_steps: int, race: Race,
            updates_per_step: float | None = None) -> dict[str, Any]:
    from stable_baselines3 import TD3
    from stable_baselines3.common.callbacks import BaseCallback

    from training.sb3_adapter import SB3VecEnv, exploration_noise, sb3_kwargs, sb3_state, silent_logger

    config, dropped = sb3_config(impl, preset, seed, cap_steps, updates_per_step)
    for line in dropped:
        race.log(f"    SB3 cannot: {line}")
    tconfig = task_config(RunOptions(task="hover", preset=preset, seed=seed))
    race.metadata = metadata = task_metadata(tconfig, QuadEnv("hover", config=tconfig))
    n = config.num_envs
    env = QuadEnv("hover", config=tconfig) if n == 1 else SB3VecEnv(QuadVectorEnv(n, "hover", config=tconfig))
    torch.set_num_threads(config.torch_threads)
    model = TD3("MlpPolicy", env, action_noise=exploration_noise(config, 4),
                **sb3_kwargs(config, config.num_envs))

    def write(path: Path) -> Path:
        return td3.save_checkpoint(path, sb3_state(model, config), env_steps=model.num_timesteps,
                                   metadata=metadata)

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            return not race.step(self.model.num_timesteps, write)

    model.set_logger(silent_logger())
    race.start()
    model.learn(total_timesteps=cap_steps, callback=Evaluate())
    return race.finish(model.num_timesteps, write)


def warm_up() -> None:
    """Pay the one-off import of torch's first optimiser (torch._dynamo, ≈3 s) outside every run."""
    torch.optim.Adam([torch.zeros(1, requires_grad=True)])


def run_one(impl: str, preset: str, seed: int, args) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix=f"sb3_hover_{impl}_") as workdir:
        race = Race(args.eval_every, args.episodes, args.cap_seconds, Path(workdir), {})
        if impl.startswith("ours"):
            return run_ours(preset, seed, args.cap_steps, race, as_sb3=impl == "ours-as-sb3",
                            updates_per_step=args.updates_per_step)
        return run_sb3(impl, preset, seed, args.cap_steps, race, args.updates_per_step)


def describe(impl: str, preset: str, updates_per_step: float | None = None) -> str:
    config = base_config(impl, preset, updates_per_step)
    name = "thesis" if impl == "sb3-thesis" else preset
    return (f"{impl}: {name} ({'-'.join(map(str, config.actor_hidden))}, lr {config.actor_lr:g}, "
            f"batch {config.batch_size}, {config.num_envs} env{'s' if config.num_envs > 1 else ''}, "
            f"{config.updates_per_step:g} updates/step, learning starts {config.learning_starts:,})")


def fmt(value: float | None, spec: str, missing: str = "not reached") -> str:
    return missing if value is None else format(value, spec)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The flat JSON: per implementation the median over seeds (of those reaching), and per seed."""
    figures: dict[str, Any] = {}
    for impl in dict.fromkeys(row["impl"] for row in rows):
        key = impl.replace("-", "_")
        mine = [row for row in rows if row["impl"] == impl]
        hits = [row for row in mine if row["steps_to_target"] is not None]
        figures[f"{key}_seeds"] = len(mine)
        figures[f"{key}_seeds_reaching_target"] = len(hits)
        for name in ("steps_to_target", "seconds_to_target", "cpu_seconds_to_target"):
            figures[f"{key}_{name}_median"] = float(np.median([r[name] for r in hits])) if hits else None
        for row in mine:
            for name in ("steps_to_target", "seconds_to_target", "cpu_seconds_to_target",
                         "final_success_rate", "final_rise_time_s", "final_steps", "train_seconds",
                         "train_cpu_seconds"):
                figures[f"{key}_seed{row['seed']}_{name}"] = row[name]
    return figures


def main() -> None:
    parser = bench_parser(__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0],
                        help="seeds, one after the other (default: 0)")
    parser.add_argument("--impls", nargs="+", choices=IMPLS, default=list(DEFAULT_IMPLS),
                        help=f"implementations to run, of {', '.join(IMPLS)} "
                             f"(default: {' '.join(DEFAULT_IMPLS)})")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="fast",
                        help="our preset, for ours, ours-as-sb3 and sb3-ours (default: fast)")
    parser.add_argument("--cap-steps", type=int, default=150_000,
                        help="environment steps at most per run (default: 150000, the hover training budget)")
    parser.add_argument("--cap-seconds", type=float, default=30.0,
                        help="training CPU seconds at most per run, evaluations excluded (default: 30)")
    parser.add_argument("--eval-every", type=int, default=10_000,
                        help="environment steps between evaluations (default: 10000)")
    parser.add_argument("--episodes", type=int, default=100,
                        help="hover evaluation episodes (default: 100, the protocol's)")
    parser.add_argument("--updates-per-step", type=float, metavar="U",
                        help="gradient steps per environment step for ours, ours-as-sb3 and sb3-ours "
                             "(default: the preset's; the bundled hover command uses 0.5)")
    args = parser.parse_args()
    for name in ("cap_steps", "eval_every", "episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    print(f"sb3_hover: QuadHover-v0 to success ≥ {HOVER_TARGET_SUCCESS:.0%} and rise ≤ "
          f"{HOVER_TARGET_RISE_S:g} s ({args.episodes} episodes), evaluated every {args.eval_every:,} "
          f"steps; caps {args.cap_steps:,} steps, {args.cap_seconds:g} s; {cpu_name()}, "
          f"{os.cpu_count()} cores, torch {torch.__version__.split('+')[0]}, one thread")
    warm_up()
    rows = []
    for impl in args.impls:
        print(describe(impl, args.preset, args.updates_per_step), flush=True)
        for seed in args.seeds:
            print(f"  seed {seed}", flush=True)
            rows.append({"impl": impl, "seed": seed, **run_one(impl, args.preset, seed, args)})
    print(f"\n{'implementation':<12}{'seed':>5}{'steps to target':>17}{'s to target':>13}{'cpu s':>8}"
          f"{'final steps':>13}{'success':>9}{'rise s':>8}  stop")
    for r in rows:
        print(f"{r['impl']:<12}{r['seed']:>5}{fmt(r['steps_to_target'], ','):>17}"
              f"{fmt(r['seconds_to_target'], '.1f', '-'):>13}{fmt(r['cpu_seconds_to_target'], '.1f', '-'):>8}"
              f"{r['final_steps']:>13,}{r['final_success_rate']:>9.0%}"
              f"{fmt(r['final_rise_time_s'], '.2f', '-'):>8}"
              f"  {r['stop']}")
    if args.json:
        figures = summarise(rows)
        figures = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in figures.items()}
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
