"""Train a TD3 (or DDPG) policy on the hover or the position task and export it.

The preset (training.presets: thesis = SPEC §7, fast = small networks over 16 vehicles
at once) with the options over it; a progress bar shows the live 100-episode mean
return and steps/s. DIR gets config.json (everything to reproduce the run),
checkpoints/step_N.pt every --checkpoint-every steps, final.pt, actor.onnx (SPEC §8,
ready for policy.loader), episodes.csv/.png (return per episode with its 100-episode
mean, thesis fig. 7.1), steps.csv/.png (reward per time step, mean over the vehicles,
with a moving mean, fig. 7.2) and summary.json (timings). Same arguments, same files:
the run is reproducible from --seed. Ctrl-C stops early and still writes everything.

example:
  quad train hover --preset fast --seed 0 --out runs/hover
  quad train position --reward type2 --steps 500000 --estimated-velocities --out runs/pos
  quad train position --reward type2 --algo ddpg --preset thesis --out runs/ddpg
"""

from __future__ import annotations

import argparse

from schema.cli import add_arguments as add_field_arguments
from schema.cli import values
from tools.trim_args import TRIM_HELP_TRAIN
from training.run import RunOptions, run_training


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One option per RunOptions field (schema.cli), then the output folder."""
    add_field_arguments(parser, RunOptions, suffix={"trim": TRIM_HELP_TRAIN})
    parser.add_argument("--out", required=True, metavar="DIR", help="folder to write the run into")
    parser.add_argument("--overwrite", action="store_true", help="reuse a folder that is not empty")


def run(args: argparse.Namespace) -> int:
    given = values(args, RunOptions)
    options = RunOptions(**{**given, "validate": given["validate"] or given["until_target"]})
    done = run_training(options, args.out, overwrite=args.overwrite)
    s = done.summary
    mean = s["mean_return_last_100"]
    shown = "no episode finished" if mean is None else f"mean return of the last 100 episodes {mean:.1f}"
    print(f"{args.algo} ({args.preset}) on {args.task}: {s['env_steps']:,} steps in {s['wall_s']:.1f} s "
          f"({s['steps_per_s']:,.0f} steps/s), {s['episodes']} episodes, {shown}"
          + (" (stopped early)" if s["stopped_early"] else ""))
    print(f"written to {done.out}: final.pt, actor.onnx, episodes.csv/png, steps.csv/png, config.json, "
          f"{len(done.checkpoints)} checkpoint(s)")
    if done.best is not None:
        best = s["validation"]
        unit = "s (mean rise time)" if args.task == "hover" else "m (mean worst steady-state error)"
        print(f"best validation score {best['score']:.3f} {unit}: {best['best']}, kept as best.pt and "
              f"best.onnx (scores in validation.csv)")
    return 0
