"""Sweep training options and seeds on Ray Tune, with ASHA early stopping on the validation score.

SWEEP.yaml names a recipe (training/configs/NAME.yaml, or a recipe file), the options over it,
a search space (Tune's grid_search, choice, uniform, loguniform, randint over `quad train`'s
options, seeds included), the metric and mode (default: the validation score, lower is
better), ASHA's grace period and max_t in validation rounds and the CPUs of a trial
(training/sweep_file.py describes every key). The file is checked before Ray starts. Each
trial is one `quad train --validate` run; each validation round is reported to Tune, and ASHA
stops the trials that fall behind. DIR gets results.csv and results.md (the trials ranked),
best/actor.onnx (the best trial's best checkpoint exported, with best/checkpoint.pt and
best/trial.json, the command that repeats it) and sweep.json; Ray's own results (every round,
each trial's run folder, the checkpoints) go under --storage (default DIR/ray).

Without --address (or RAY_ADDRESS) Ray starts here with every core (or --cpus); with it the
same sweep runs on that cluster, whose nodes have quadrl[train] installed.

example:
  quad sweep bench/sweeps/hover.yaml --out runs/sweep-hover
  quad sweep bench/sweeps/hover.yaml --out runs/sweep-hover --cpus 2 --overwrite
  quad sweep bench/sweeps/hover.yaml --out runs/sweep --address ray://head:10001 --storage s3://bucket/sweeps
"""

from __future__ import annotations

import argparse
from collections import Counter

from training.sweep_file import read_sweep


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sweep", metavar="SWEEP.yaml", help="the sweep file")
    parser.add_argument("--out", metavar="DIR", required=True,
                        help="folder for results.csv, results.md, best/ and sweep.json")
    parser.add_argument("--address", metavar="ADDR",
                        help="a Ray cluster to run on (default: RAY_ADDRESS; with neither, Ray starts here)")
    parser.add_argument("--storage", metavar="PATH_OR_URI",
                        help="where Ray keeps its results: a folder or a filesystem URI Ray accepts, e.g. "
                             "s3://bucket/sweeps (default: DIR/ray)")
    parser.add_argument("--cpus", type=positive_int, metavar="N",
                        help="CPUs of the Ray instance started here (default: all)")
    parser.add_argument("--dashboard", action="store_true",
                        help="start Ray's dashboard with the Ray instance started here (needs ray[default])")
    parser.add_argument("--overwrite", action="store_true", help="reuse a folder that is not empty")


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    sweep = read_sweep(args.sweep)
    try:
        from training.sweep import RayTarget, run_sweep
    except ImportError as exc:
        raise ValueError(f"quad sweep needs Ray Tune ({exc.name} is missing): "
                         f"pip install 'quadrl[train]'") from None
    print(f"{sweep.source}: {sweep.trials} trial(s) of up to {sweep.rounds} validation round(s), "
          f"{sweep.metric} ({sweep.mode}), ASHA grace period {sweep.asha.grace_period}, max_t {sweep.max_t}")
    outcome = run_sweep(sweep, args.out, RayTarget(args.address, args.cpus, args.dashboard), args.storage,
                        args.overwrite)
    print(f"{len(outcome.trials)} trial(s) in {outcome.wall_s:.0f} s: "
          + ", ".join(f"{n} {s}" for s, n in counts(outcome).items()))
    print(f"written to {args.out}: results.csv, results.md, sweep.json"
          + (", best/actor.onnx" if outcome.best else "") + f"; Ray's results in {outcome.experiment}")
    if outcome.best is None:
        print("no trial reported a validation round (errors in sweep.json)")
        return 1
    best = outcome.best
    print(f"best: trial {best['trial']} {best['config']}, {sweep.metric} {best[sweep.metric]:.4g} at round "
          f"{best['round']} ({best['env_steps']} steps)")
    return 0


def counts(outcome) -> dict[str, int]:
    """Trials per status."""
    return dict(Counter(trial.status for trial in outcome.trials))
