"""The set-point trim's flags, shared by `quad train` and `quad evaluate`: RunOptions' trim fields."""

from __future__ import annotations

import argparse

from schema.cli import add_arguments
from training.run import RunOptions

TRIM_FIELDS = ("trim", "trim_radius_m", "trim_limit_m")
TRIM_HELP_TRAIN = ("; recorded in the policy's metadata (target_trim) and applied by --validate, quad "
                   "evaluate and the runtime; the learner trains without it")
"""The end of --trim's help in `quad train`."""


def add_trim_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """--trim KXY KZ, --trim-radius M, --trim-limit M (args.trim, args.trim_radius,
    args.trim_limit); `what` ends the --trim help."""
    add_arguments(parser, RunOptions, TRIM_FIELDS, suffix={"trim": f"; {what}"},
                  dest={"trim_radius_m": "trim_radius", "trim_limit_m": "trim_limit"})
