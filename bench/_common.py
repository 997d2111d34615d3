"""What every benchmark shares: its command line (SPEC §14: `--json OUT`) and the machine's name."""

from __future__ import annotations

import argparse
import platform


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def parser(doc: str, runs: int | None = None) -> argparse.ArgumentParser:
    """The benchmark's command line: `--json OUT`, and `--runs N` where it repeats runs."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", metavar="OUT", help="also write the figures as flat JSON")
    if runs is not None:
        parser.add_argument("--runs", type=int, default=runs, help=f"timed runs (default: {runs})")
    return parser
