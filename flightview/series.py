"""Pure functions over a log's arrays: what the page shows, reduced to what it can draw.

Long logs are downsampled by a fixed stride (every k-th row, the last row kept); a time step
longer than GAP_FACTOR times the log's median step is a gap (lost frames, SPEC §10) and the
lines break at every gap that the shown resolution can see, so nothing is drawn across
missing data. Supervisor modes become runs [t_start, t_end) computed at full resolution, so
a mode held for a single tick still shows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GAP_FACTOR = 1.5
"""A step longer than this many median steps is a gap (one lost frame doubles the step)."""


def stride_for(rows: int, max_points: int) -> int:
    """The smallest stride that keeps at most `max_points` rows of `rows` (1: every row)."""
    if max_points < 2:
        raise ValueError(f"max_points={max_points!r}: a line needs at least 2 points")
    if rows <= max_points:
        return 1
    return math.ceil((rows - 1) / (max_points - 1))


def shown_rows(rows: int, stride: int) -> np.ndarray:
    """Indices of the rows kept: 0, stride, 2·stride, …, and the last row."""
    index = np.arange(0, rows, stride)
    if index[-1] != rows - 1:
        index = np.append(index, rows - 1)
    return index


def median_step(t: np.ndarray) -> float:
    steps = np.diff(np.asarray(t, dtype=float))
    return float(np.median(steps)) if steps.size else math.nan


@dataclass(frozen=True)
class Gaps:
    """The gaps of one log's time column."""

    count: int
    """Steps longer than GAP_FACTOR median steps."""
    longest_s: float
    """The longest step [s] (0 for a log without gaps)."""
    breaks: np.ndarray
    """For each shown row after the first: whether the line breaks before it (bool [shown - 1])."""
    break_above_s: float
    """Shown points further apart than this [s] are not joined."""


def gaps(t: np.ndarray, index: np.ndarray, stride: int) -> Gaps:
    """Where the time column `t` has gaps, and where the lines through the rows `index` break.

    Shown points are joined when they are at most GAP_FACTOR × stride median steps apart:
    a gap narrower than the spacing of the shown points cannot be seen at that resolution.
    """
    t = np.asarray(t, dtype=float)
    step = median_step(t)
    steps = np.diff(t)
    long = steps > GAP_FACTOR * step
    threshold = GAP_FACTOR * stride * step
    return Gaps(count=int(long.sum()), longest_s=float(steps[long].max()) if long.any() else 0.0,
                breaks=np.diff(t[index]) > threshold, break_above_s=threshold)


def with_breaks(values: np.ndarray, breaks: np.ndarray) -> list[float | None]:
    """`values` as a list with None at every non-finite value and before every break."""
    out: list[float | None] = []
    for i, v in enumerate(np.asarray(values, dtype=float).tolist()):
        if i and breaks[i - 1]:
            out.append(None)
        out.append(v if math.isfinite(v) else None)
    return out


def runs(t: np.ndarray, codes: np.ndarray) -> list[tuple[float, float, int]]:
    """(t_start, t_end, code) of each run of equal codes; a run ends where the next begins,
    the last at the last row's time. Non-finite codes (no mode logged) start no run."""
    t = np.asarray(t, dtype=float)
    codes = np.asarray(codes, dtype=float)
    if not t.size:
        return []
    change = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])
    ends = np.r_[change[1:], t.size - 1]
    return [(float(t[a]), float(t[b]), int(codes[a])) for a, b in zip(change, ends)
            if math.isfinite(codes[a])]


def waypoints(target: np.ndarray, max_count: int) -> np.ndarray:
    """The distinct consecutive targets [K, 3] of a target column block [N, 3] (rows with a
    non-finite value skipped), or none [0, 3] when more than `max_count` (a moving target)."""
    target = np.asarray(target, dtype=float)
    target = target[np.isfinite(target).all(axis=1)]
    if not len(target):
        return np.zeros((0, 3))
    keep = np.r_[True, (np.diff(target, axis=0) != 0).any(axis=1)]
    found = target[keep]
    return found if len(found) <= max_count else np.zeros((0, 3))
