"""Train a TD3 (or DDPG) policy on the hover or the position task and export it.

The preset (training.presets: thesis = SPEC §7, fast = small networks over 16 vehicles
at once) with the options over it; a progress bar shows the live 100-episode mean
return and steps/s. DIR gets config.json (everything to reproduce the run),
checkpoints/step_N.pt every --checkpoint-every steps, final.pt, actor.onnx (SPEC §8,
ready for policy.loader), episodes.csv/.png (return per episode with its 100-episode
mean, thesis fig. 7.1), steps.csv/.png (reward per time step, mean over the vehicles,
with a moving mean, fig. 7.2), summary.json (timings), tensorboard/ (TensorBoard logs)
and resume.pt (the training state). Same arguments, same files: the run is reproducible
from --seed. Ctrl-C stops early and still writes everything; --resume DIR goes on from
where it stopped, to the same weights as a run never stopped. --config RECIPE.yaml takes
the options from a file (training/configs/ holds the bundled policies' recipes).

example:
  quad train hover --preset fast --seed 0 --out runs/hover
  quad train position --reward type2 --steps 500000 --estimated-velocities --out runs/pos
  quad train position --reward type2 --algo ddpg --preset thesis --out runs/ddpg
  quad train --resume runs/pos --steps 800000
  quad train --config training/configs/position.yaml --seed 4 --out runs/pos4
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from schema.cli import add_arguments as add_field_arguments
from schema.cli import values
from tools.trim_args import TRIM_HELP_TRAIN
from training.configs import read_recipe
from training.run import RESUMABLE, RunOptions, resume_training, run_training

GIVEN = "given_options"
"""The namespace attribute that lists the options given on the command line (by field name)."""

ACTIONS = (None, "store", "store_true", "store_false", "store_const")
"""The argparse actions of RunOptions' options (schema.cli), made to record that they were given."""


def recording(action: type[argparse.Action]) -> type[argparse.Action]:
    """`action` that also adds its field to the namespace's GIVEN set when the command line
    gives it (a positional left out is called with its default: not given)."""

    class Recorded(action):
        def __call__(self, parser, namespace, values, option_string=None):
            super().__call__(parser, namespace, values, option_string)
            if self.option_strings or values is not self.default:
                setattr(namespace, GIVEN, getattr(namespace, GIVEN, frozenset()) | {self.dest})

    return Recorded


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One option per RunOptions field (schema.cli), then the output folder and --resume."""
    for name in ACTIONS:
        parser.register("action", name, recording(parser._registry_get("action", name)))
    add_field_arguments(parser, RunOptions, suffix={"trim": TRIM_HELP_TRAIN})
    parser.add_argument("--out", metavar="DIR", help="folder to write the run into (required for a new run)")
    parser.add_argument("--overwrite", action="store_true", help="reuse a folder that is not empty")
    parser.add_argument("--config", metavar="RECIPE.yaml",
                        help="take the options from a recipe, a YAML mapping of option names (with "
                             "underscores: learning_rate) to values, e.g. training/configs/position.yaml; "
                             "options given here win over it")
    parser.add_argument("--resume", metavar="RUN_DIR",
                        help=f"go on with the stopped run in RUN_DIR from its resume.pt, to --steps "
                             f"(default: its own); only {', '.join('--' + n for n in RESUMABLE)} may differ "
                             f"from its options")


def given(args: argparse.Namespace) -> dict[str, Any]:
    """The RunOptions fields the command line gave, with their values."""
    names = getattr(args, GIVEN, frozenset())
    return {name: value for name, value in values(args, RunOptions).items() if name in names}


def options_of(args: argparse.Namespace) -> RunOptions:
    """A new run's options: the command line's over the recipe's (--config) over RunOptions'
    defaults; --until-target implies --validate."""
    recipe = {} if args.config is None else read_recipe(args.config)
    if args.task is None and "task" not in recipe:
        raise ValueError("name the task (hover or position), or --config RECIPE.yaml, or --resume RUN_DIR")
    chosen = {**recipe, **given(args)}
    validate = chosen.get("validate", False) or chosen.get("until_target", False)
    return RunOptions(**{**chosen, "validate": validate})


def start(args: argparse.Namespace):
    """Train: a new run into --out, or the stopped run of --resume."""
    if args.resume is None:
        if args.out is None:
            raise ValueError("--out DIR is required (the folder to write the run into)")
        return run_training(options_of(args), args.out, overwrite=args.overwrite)
    if args.config is not None:
        raise ValueError("--resume goes on with the run's own options; leave out --config")
    if args.out is not None and Path(args.out) != Path(args.resume):
        raise ValueError(f"--resume writes into its own folder {args.resume}; leave out --out {args.out}")
    return resume_training(args.resume, **given(args))


def run(args: argparse.Namespace) -> int:
    done = start(args)
    s, options = done.summary, done.options
    mean = s["mean_return_last_100"]
    shown = "no episode finished" if mean is None else f"mean return of the last 100 episodes {mean:.1f}"
    print(f"{options.algo} ({options.preset}) on {options.task}: {s['env_steps']:,} steps in "
          f"{s['wall_s']:.1f} s ({s['steps_per_s']:,.0f} steps/s), {s['episodes']} episodes, {shown}"
          + (" (stopped early)" if s["stopped_early"] else ""))
    print(f"written to {done.out}: final.pt, actor.onnx, episodes.csv/png, steps.csv/png, config.json, "
          f"resume.pt, {len(done.checkpoints)} checkpoint(s)")
    if done.best is not None:
        best = s["validation"]
        unit = "s (mean rise time)" if options.task == "hover" else "m (mean worst steady-state error)"
        print(f"best validation score {best['score']:.3f} {unit}: {best['best']}, kept as best.pt and "
              f"best.onnx (scores in validation.csv)")
    return 0
