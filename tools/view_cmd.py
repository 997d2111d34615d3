"""Look at flights: one self-contained interactive HTML page from SPEC §10 flight logs.

The page shows the 3D path with its waypoints; position, attitude and motor commands
against time; the supervisor's modes as lanes and as bands behind every panel; for a SITL
runtime log (DIR/logs/ beside DIR/truth.csv) the estimate against the true state. Several
logs are overlaid, one colour each. Everything is inside the file (no network, no CDN):
open it in any browser, offline. Logs longer than --max-points rows are drawn every k-th
row, and the page says so. `quad sitl`, `simulate`, `import-log` and `discrepancy` write
the same page beside their other outputs (skip it with their --no-view).

example:
  quad view demo/sitl/logs/flight-*.csv --out flight.html
  quad view b2.csv b3.csv b5.csv --out nanobench.html --title "NanoBench flights"
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from flightview.page import ViewConfig, write_page


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = ViewConfig()
    parser.add_argument("logs", nargs="+", metavar="LOG.csv", help="flight logs (SPEC §10) to show, overlaid")
    parser.add_argument("--out", required=True, metavar="PAGE.html", help="the page to write")
    parser.add_argument("--title", help="the page's title (default: the logs' names)")
    parser.add_argument("--max-points", type=int, default=defaults.max_points, metavar="N",
                        help=f"rows drawn per log at most; longer logs are drawn every k-th row "
                             f"(default: {defaults.max_points})")


def add_skip_option(parser: argparse.ArgumentParser, where: str) -> None:
    """`--no-view` for a command that writes the flight page beside its outputs."""
    parser.add_argument("--no-view", action="store_true",
                        help=f"do not write the interactive flight page {where} (see quad view)")


def write_beside(out: str | Path, logs: list[str | Path], title: str,
                 keep: Sequence[str | Path] = ()) -> Path:
    """The flight page of a command's logs, written to `out` (never over a log or a file in
    `keep`); prints where it went."""
    path = write_page(out, logs, ViewConfig(title=title), keep=keep)
    print(f"flight page written to {path}")
    return path


def run(args: argparse.Namespace) -> int:
    if args.max_points < 2:
        raise ValueError(f"--max-points {args.max_points}: a line needs at least 2 points")
    config = ViewConfig(max_points=args.max_points, title=args.title)
    path = write_page(args.out, args.logs, config)
    print(f"{len(args.logs)} log(s) drawn; page written to {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0
