"""Close the loop: measured flights → extended model → a policy retrained on it, old and new compared.

Runs the discrepancy analysis of the logs against --vehicle (as `quad discrepancy`), writes
the extended vehicle, trains a --task policy on it by the recipe (default: the bundled
policy's, training/configs/TASK.yaml) with every fitted parameter drawn per episode
within ± --spread standard errors of its value, exports the actor as DIR/actor.onnx
(metadata vehicle_file and vehicle_sha256 name DIR/vehicle_extended.yaml), and evaluates
the old policy (--policy, default the bundled one) and the new one by SPEC §7's protocol
on the extended and on the nominal vehicle. DIR/report.json and DIR/summary.md hold both
side by side; DIR/discrepancy/, DIR/train/ and DIR/evaluation/ the stages' own files.

Every argument is checked before any work (the logs, the vehicle, the old policy's task,
the recipe and the training options, --out absent or empty); progress goes to stderr as
timed lines, the training's bar on a terminal.

example:
  quad adapt flight.csv --vehicle sim/vehicles/thesis.yaml --task hover --out runs/adapt-hover
  quad adapt f1.csv f2.csv --vehicle my_quad.yaml --task position --policy old.onnx --out runs/adapt
  quad adapt flight.csv --vehicle my_quad.yaml --task hover --steps 60000 --spread 3 --out runs/adapt-3
"""

from __future__ import annotations

import argparse
import math

from adapt.loop import TASKS, AdaptOptions, adapt
from discrepancy.progress import Progress
from sim.trajectories import TRAJECTORIES
from tools.discrepancy_cmd import check_logs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = AdaptOptions(logs=(), vehicle="", task="hover")
    parser.add_argument("logs", nargs="+", metavar="LOG.csv", help="flight logs (SPEC §10) of one vehicle")
    parser.add_argument("--vehicle", required=True, metavar="V.yaml", help="the nominal vehicle model")
    parser.add_argument("--task", required=True, choices=TASKS, help="what the new policy does")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for everything (absent or empty)")
    parser.add_argument("--policy", metavar="OLD.onnx",
                        help="the policy the logs were flown with, compared with the new one (default: the "
                             "bundled policy of the task); its task must be --task")
    parser.add_argument("--recipe", metavar="RECIPE.yaml",
                        help="training recipe (default: training/configs/TASK.yaml, the bundled policy's)")
    parser.add_argument("--steps", type=int, metavar="N", help="training steps (default: the recipe's)")
    parser.add_argument("--seed", type=int, metavar="N", help="training seed (default: the recipe's)")
    parser.add_argument("--init-from", metavar="CKPT.pt",
                        help="warm start from this checkpoint (same task, layout and network sizes)")
    parser.add_argument("--spread", type=float, default=defaults.spread, metavar="K",
                        help="each fitted parameter is drawn within ± K standard errors of its value "
                             f"(default: {defaults.spread:g}; 0: trained at the fitted values)")
    parser.add_argument("--min-spread", type=float, default=defaults.min_spread, metavar="REL",
                        help="… or within ± REL·|value| where that is wider (a fit's standard error "
                             f"counts only the noise; default: {defaults.min_spread:g})")
    parser.add_argument("--episodes", type=int, default=defaults.episodes, metavar="N",
                        help=f"hover evaluation episodes (default: {defaults.episodes})")
    parser.add_argument("--trajectory", default=defaults.trajectory, choices=["all", *TRAJECTORIES],
                        help="position evaluation: one trajectory or all (default: all)")


def options_of(args: argparse.Namespace) -> AdaptOptions:
    """The adaptation the command line asks for; ValueError for a bad number or a log given twice."""
    if not math.isfinite(args.spread) or args.spread < 0:
        raise ValueError(f"--spread {args.spread}: must be a number of standard errors, not negative")
    if not math.isfinite(args.min_spread) or args.min_spread < 0:
        raise ValueError(f"--min-spread {args.min_spread}: must be a share of the value, not negative")
    for flag, value in (("--steps", args.steps), ("--episodes", args.episodes)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} {value}: must be positive")
    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed {args.seed}: must not be negative")
    check_logs(args.logs, [])
    return AdaptOptions(logs=tuple(args.logs), vehicle=args.vehicle, task=args.task, policy=args.policy,
                        recipe=args.recipe, steps=args.steps, seed=args.seed, init_from=args.init_from,
                        spread=args.spread, min_spread=args.min_spread, episodes=args.episodes,
                        trajectory=args.trajectory)


def run(args: argparse.Namespace) -> int:
    done = adapt(options_of(args), args.out, progress=Progress())
    report = done.report
    causes = report["discrepancy"]["causes"]
    if not causes:
        print(f"cause: none; nothing to adapt. Wrote {done.out / 'report.json'}, {done.out / 'summary.md'}")
        return 0
    gain = report["discrepancy"]["gain"]
    print(f"causes: {', '.join(c['effect'] for c in causes)} (held-out gain {gain:.1%})")
    print(f"{'vehicle':>9} {'figure':>40} {'old':>10} {'new':>10}")
    for row in report["comparison"]:
        old, new = (("-" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v))
                    for v in (row["old"], row["new"]))
        print(f"{row['model']:>9} {row['figure']:>40} {old:>10} {new:>10}")
    print(f"{report['seconds']['total']:.0f} s; wrote {done.actor}, {done.out / 'vehicle_extended.yaml'}, "
          f"{done.out / 'report.json'}, {done.out / 'summary.md'}")
    return 0
