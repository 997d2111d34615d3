"""Write the flight page: logs in, one self-contained HTML file out (I/O at this edge only).

The page inlines its script, its style and its data (JSON in a `<script type=
"application/json">`); its Content-Security-Policy allows no request at all, so it opens
offline and cannot fetch anything even if asked to. A SITL runtime log (sidecar kind
`runtime`, written under DIR/logs/) is paired with the simulator's truth DIR/truth.csv
when that file is there (sidecar kind `sitl-truth`): the page then shows the estimate
against the true state.
"""

from __future__ import annotations

import html
import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from flightview.payload import Flight, payload, unique_names
from sim.flightlog import FlightLog, FlightLogError, check_not_overwriting, read_log, sidecar_path

ASSETS = Path(__file__).resolve().parent / "assets"
TRUTH_NAME = "truth.csv"
"""The simulator's true state in a SITL output folder (sitl.simulator writes it)."""


@dataclass(frozen=True)
class ViewConfig:
    """How the page is made."""

    max_points: int = 2000
    """Rows drawn per log at most: longer logs are shown every k-th row (the page says so)."""
    title: str | None = None
    """The page's title (default: the logs' names)."""


def sitl_truth(log: FlightLog) -> Path | None:
    """The truth a SITL runtime log is compared with: DIR/truth.csv beside DIR/logs/."""
    if log.sidecar.get("kind") != "runtime":
        return None
    path = log.path.resolve().parent.parent / TRUTH_NAME
    return path if path.is_file() else None


def read_flights(paths: Sequence[str | Path]) -> list[Flight]:
    """Every log read and checked (FlightLogError naming the file), each SITL one with its truth."""
    if not paths:
        raise ValueError("no flight log given")
    flights = []
    for path, name in zip(paths, unique_names(paths)):
        log = read_log(path)
        truth_path = sitl_truth(log)
        truth = read_log(truth_path) if truth_path is not None else None
        if truth is not None and truth.sidecar.get("kind") != "sitl-truth":
            truth = None
        flights.append(Flight(log, name, truth))
    return flights


def render(data: dict) -> str:
    """The HTML page of a payload: template, style, script and data inlined."""
    template = (ASSETS / "page.html").read_text()
    # JSON inside <script>: "</" would end the element; "<\/" is the same JSON string
    embedded = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    parts = {"title": html.escape(data["title"]), "style": (ASSETS / "view.css").read_text(),
             "script": (ASSETS / "view.js").read_text(), "data": embedded}
    return re.sub(r"\{\{(\w+)\}\}", lambda m: parts[m[1]], template)     # one pass: no part is re-read


def embedded_data(page: str) -> dict:
    """The payload a page carries (what its script draws), read back from the page's text."""
    found = re.search(r'<script id="flight-data" type="application/json">(.*?)</script>', page, re.S)
    if found is None:
        raise ValueError("not a flight page: no flight-data element")
    return json.loads(found.group(1))


def check_out(out: str | Path, logs: Sequence[str | Path], keep: Sequence[str | Path] = ()) -> Path:
    """The page's path, refused (ValueError naming it) when it is a folder, one of the logs or
    their sidecars, or a file of `keep`."""
    out = Path(out)
    if out.is_dir():
        raise ValueError(f"{out}: is a folder; give the page's file name (e.g. {out / 'flight.html'})")
    try:
        check_not_overwriting([out], [q for p in logs for q in (Path(p), sidecar_path(p))] + list(keep))
    except FlightLogError as exc:
        raise ValueError(str(exc)) from None
    return out


def write_page(out: str | Path, paths: Sequence[str | Path], config: ViewConfig = ViewConfig(),
               keep: Sequence[str | Path] = ()) -> Path:
    """Read the logs at `paths` and write their page to `out` (atomically); returns `out`.
    `out` must be none of the logs, their sidecars and truths, nor a file of `keep`."""
    if config.max_points < 2:
        raise ValueError(f"max_points {config.max_points}: a line needs at least 2 points")
    flights = read_flights(paths)
    out = check_out(out, [*paths, *(f.truth.path for f in flights if f.truth is not None)], keep)
    title = config.title or ", ".join(f.name for f in flights)
    text = render(payload(flights, config.max_points, title))
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(f".{out.name}.partial")
    try:
        partial.write_text(text)
        os.replace(partial, out)
    finally:
        partial.unlink(missing_ok=True)      # a failed write (a full disk) leaves no stray file
    return out
