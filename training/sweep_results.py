"""The results table of a sweep (training.sweep): the trials ranked by their best round.

Pure functions over plain data, so the ranking is tested without Ray: a `Trial` holds what
Tune returned for one trial (its searched options, every round it reported, how it ended),
`ranked` orders them, `table` makes the rows of results.csv and results.md.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

TUNE_COLUMNS = frozenset({"training_iteration", "timestamp", "time_this_iter_s", "time_total_s", "pid",
                          "time_since_restore", "iterations_since_restore", "checkpoint_dir_name", "done",
                          "date", "hostname", "node_ip", "trial_id", "env_steps", "should_checkpoint"})
"""What Tune adds to every reported round (and env_steps, shown on its own): not a figure."""


@dataclass
class Trial:
    """One trial as Tune returned it."""

    name: str
    config: dict[str, Any]
    """the searched options' values"""
    status: str
    """completed, target met, stopped by ASHA or error"""
    rounds: list[dict[str, Any]] = field(default_factory=list)
    """every reported round: the figures, training_iteration and env_steps"""
    error: str | None = None
    path: str = ""
    """the trial's folder in Ray's storage"""


def best_round(trial: Trial, metric: str, mode: str) -> dict[str, Any] | None:
    """The trial's round with the best metric (the first of equal ones); None without one."""
    scored = [r for r in trial.rounds if is_number(r.get(metric))]
    if not scored:
        return None
    pick = min if mode == "min" else max
    return pick(scored, key=lambda r: r[metric])


def ranked(trials: list[Trial], metric: str, mode: str) -> list[Trial]:
    """Trials best first by their best round's metric; those without a round last; equal
    values in Tune's trial order."""
    sign = 1.0 if mode == "min" else -1.0

    def key(item: tuple[int, Trial]) -> tuple[int, float, int]:
        best = best_round(item[1], metric, mode)
        return (1, 0.0, item[0]) if best is None else (0, sign * best[metric], item[0])

    return [t for _, t in sorted(enumerate(trials), key=key)]


def figure_names(trials: list[Trial], metric: str) -> list[str]:
    """The reported figures beside the metric, in the order they first appear."""
    names: dict[str, None] = {}
    for trial in trials:
        for r in trial.rounds:
            names |= {k: None for k in r if k not in TUNE_COLUMNS and k != metric and "/" not in k}
    return list(names)


def table(trials: list[Trial], metric: str, mode: str) -> list[dict[str, Any]]:
    """results.csv's rows, `trials` ranked: rank, trial, the searched options, status, the
    best round's metric, round and env_steps, the rounds reported, the best round's other
    figures."""
    others = figure_names(trials, metric)
    rows = []
    for rank, trial in enumerate(ranked(trials, metric, mode), 1):
        best = best_round(trial, metric, mode) or {}
        rows.append({"rank": rank, "trial": trial.name, **trial.config, "status": trial.status,
                     metric: best.get(metric), "best_round": whole(best.get("training_iteration")),
                     "env_steps": whole(best.get("env_steps")), "rounds": len(trial.rounds),
                     **{name: best.get(name) for name in others}})
    return rows


def write_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    columns = list(dict.fromkeys(k for row in rows for k in row))
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: "" if row.get(k) is None else row.get(k) for k in columns} for row in rows)
    return path


def write_markdown(rows: list[dict[str, Any]], path: Path, heading: list[str]) -> Path:
    """`heading` lines, then the rows as a markdown table."""
    columns = list(dict.fromkeys(k for row in rows for k in row))
    lines = [*heading, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(shown(row.get(k)) for k in columns) + " |" for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def shown(value: Any) -> str:
    """A cell: numbers to four significant digits, nothing for None or NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value).replace("|", "\\|")


def is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and not math.isnan(value)


def whole(value: Any) -> int | None:
    """A count Tune's table holds as a float, as an int (None as it is)."""
    return None if value is None else int(value)
