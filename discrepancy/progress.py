"""Progress of a long analysis as lines on a stream (stderr for the command): no long silences.

Each line starts with the seconds since the start; a stage with several parts draws a bar
of its share done (`[#####·····] 3/6`). Plain lines, not carriage-return redraws, so that a
log file or a pipe reads as well as a terminal.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def bar(done: int, total: int, width: int = 12) -> str:
    """`[####········] 4/12`: the share of `total` parts done."""
    total = max(total, 1)
    filled = round(width * min(max(done, 0), total) / total)
    return f"[{'#' * filled}{'·' * (width - filled)}] {done}/{total}"


class Progress:
    """A progress callback: `progress(message)` writes one timed line to `stream`."""

    def __init__(self, stream: TextIO | None = None, clock=time.perf_counter):
        self.stream = stream
        self.clock = clock
        self.start = clock()

    def __call__(self, message: str) -> None:
        stream = self.stream if self.stream is not None else sys.stderr
        print(f"[{self.clock() - self.start:6.1f} s] {message}", file=stream, flush=True)


def silent(message: str) -> None:
    """A progress callback that says nothing (the library default)."""


__all__ = ["Progress", "bar", "silent"]
