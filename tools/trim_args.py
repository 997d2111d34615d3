"""The set-point trim's flags, shared by `quad train` and `quad evaluate`."""

from __future__ import annotations

import argparse


def add_trim_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """--trim KXY KZ, --trim-radius M, --trim-limit M; `what` ends the --trim help."""
    parser.add_argument("--trim", type=float, nargs=2, metavar=("KXY", "KZ"),
                        help="position: fly the policy with a set-point trim, a slow integrator that "
                             "moves the target the policy is shown by ∫ k·(target − position) dt, "
                             f"gains KXY (x, y) and KZ (z) in 1/s (the bundled policy: 0.4 2.0); {what}")
    parser.add_argument("--trim-radius", type=float, metavar="M",
                        help="the trim integrates only within M metres of the target (default: always)")
    parser.add_argument("--trim-limit", type=float, metavar="M",
                        help="the trim's largest offset per axis [m] (default: 0.3)")
