"""`quad`: the project's one command line; each capability adds a subcommand here."""

from __future__ import annotations

import argparse
import sys

from tools import evaluate_cmd, export_policy_cmd, motors_cmd, replay_cmd, simulate_cmd, sysid_cmd, train_cmd

# The explicit table of subcommands: name → module with `add_arguments(parser)` and `run(args)`.
COMMANDS = {
    "simulate": simulate_cmd,
    "replay": replay_cmd,
    "sysid": sysid_cmd,
    "motors": motors_cmd,
    "export-policy": export_policy_cmd,
    "evaluate": evaluate_cmd,
    "train": train_cmd,
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quad",
        description="quadrl: simulate, train, evaluate and fly a reinforcement-learned quadcopter "
                    "controller, and find out why the real flight differs from the simulation.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module in COMMANDS.items():
        doc = (module.__doc__ or "").strip()
        summary = doc.splitlines()[0] if doc else name
        cmd = sub.add_parser(name, help=summary, description=doc,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(cmd)
        cmd.set_defaults(run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (ValueError, OSError) as exc:   # bad input: one clear line, no traceback
        print(f"quad {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
