"""`quad`: the project's one command line; each capability adds a subcommand here."""

from __future__ import annotations

import argparse
import difflib
import importlib
import sys
from importlib import metadata
from types import ModuleType

# The explicit table of subcommands: name → (module with `add_arguments(parser)` and `run(args)`,
# one-line summary). Only the chosen subcommand's module is imported, so `quad simulate` does
# not pay for torch and a subcommand's heavy imports stay its own.
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("tools.simulate_cmd", "fly a controller through a trajectory in the simulator"),
    "replay": ("tools.replay_cmd", "replay a flight log's motor commands through a vehicle model"),
    "sysid": ("tools.sysid_cmd", "system identification: testbench fit, inertia, flight-log fit"),
    "motors": ("tools.motors_cmd", "motor test: spin motors through a driver, one at a time"),
    "train": ("tools.train_cmd", "train a TD3/DDPG policy on the hover or position task"),
    "sweep": ("tools.sweep_cmd", "sweep training options and seeds on Ray Tune (ASHA early stopping)"),
    "evaluate": ("tools.evaluate_cmd", "evaluate a policy with the thesis' protocol"),
    "export-policy": ("tools.export_policy_cmd", "export a training checkpoint to an ONNX actor"),
    "sitl": ("tools.sitl_cmd", "software in the loop: fly the flight runtime against the simulator process"),
    "sitl-campaign": ("tools.sitl_campaign_cmd", "fault campaign: SITL flights with faults drawn from seeds"),
    "mocap-bridge": ("tools.mocap_bridge_cmd", "republish a Vicon Tracker UDP stream as NED poses on Zenoh"),
    "discrepancy": ("tools.discrepancy_cmd", "name what the model gets wrong on measured flights"),
    "adapt": ("tools.adapt_cmd", "measured flights → extended model → a retrained policy, old and new "
                                 "compared"),
    "import-log": ("tools.import_log_cmd", "import a NanoBench CSV or PX4 ULog as a flight log"),
    "keys": ("tools.keys_cmd", "make the TLS certificates and the MAVLink signing key that secure the links"),
    "view": ("tools.view_cmd", "one interactive HTML page of flight logs: 3D path, time plots, modes"),
}


def command_module(name: str) -> ModuleType:
    """The module behind subcommand `name`, imported on first use."""
    return importlib.import_module(COMMANDS[name][0])


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    """Every subcommand is listed; only the one named in `argv` gets its options built."""
    parser = argparse.ArgumentParser(
        prog="quad",
        description="quadrl: simulate, train, evaluate and fly a reinforcement-learned quadcopter "
                    "controller, and find out why the real flight differs from the simulation.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    chosen = first_word(argv)
    for name, (_, summary) in COMMANDS.items():
        if name != chosen:
            sub.add_parser(name, help=summary)
            continue
        module = command_module(name)
        cmd = sub.add_parser(name, help=summary, description=(module.__doc__ or summary).strip(),
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(cmd)
        cmd.set_defaults(run=module.run, parser=cmd)
    return parser


def version() -> str:
    """The installed quadrl's version (pyproject.toml's), or "unknown" outside an install."""
    try:
        return metadata.version("quadrl")
    except metadata.PackageNotFoundError:
        return "unknown"


def first_word(argv: list[str]) -> str | None:
    """The subcommand's place in `argv`: its first argument that is not an option."""
    return next((a for a in argv if not a.startswith("-")), None)


def unknown_command(word: str | None) -> str | None:
    """Why `word` is not a subcommand, with the nearest ones (difflib); None if it is one."""
    if word is None or word in COMMANDS:
        return None
    near = difflib.get_close_matches(word, COMMANDS, n=3, cutoff=0.6)
    hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
    return f"unknown command {word!r}{hint} (commands: {', '.join(COMMANDS)})"


def unknown_options(parser: argparse.ArgumentParser, extras: list[str]) -> str:
    """argparse's 'unrecognized arguments' for `extras`, with the nearest option of `parser`
    for each mistyped one (difflib)."""
    options = [o for action in parser._actions for o in action.option_strings if o.startswith("--")]
    hints = []
    for word in extras:
        name = word.split("=", 1)[0]
        if name.startswith("--"):
            near = difflib.get_close_matches(name, options, n=2, cutoff=0.6)
            if near:
                hints.append(f"{name}: did you mean {' or '.join(near)}?")
    return f"unrecognized arguments: {' '.join(extras)}" + ("; " + "; ".join(hints) if hints else "")


def run_reporting_errors(name: str, run, args: argparse.Namespace) -> int:
    """`run(args)`, with bad input (ValueError, OSError) as one clear line and exit status 2."""
    try:
        return int(run(args) or 0)
    except (ValueError, OSError) as exc:   # bad input: one clear line, no traceback
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    wrong = unknown_command(first_word(argv))
    if wrong is not None:
        parser.error(wrong)
    args, extras = parser.parse_known_args(argv)
    if extras:
        args.parser.error(unknown_options(args.parser, extras))
    return run_reporting_errors(f"quad {args.command}", args.run, args)


def standalone(prog: str, command: str, argv: list[str] | None = None) -> int:
    """One subcommand as its own console script (`export-policy`, `sitl-bench`)."""
    module = command_module(command)
    parser = argparse.ArgumentParser(prog=prog, description=(module.__doc__ or "").strip(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    module.add_arguments(parser)
    return run_reporting_errors(prog, module.run, parser.parse_args(argv))


def export_policy_main(argv: list[str] | None = None) -> int:
    return standalone("export-policy", "export-policy", argv)


def sitl_bench_main(argv: list[str] | None = None) -> int:
    return standalone("sitl-bench", "sitl", argv)


if __name__ == "__main__":
    sys.exit(main())
