"""The flight log (SPEC §10), written by a background thread so the control loop never waits on disk.

The loop calls `append(values)`: one copy into a preallocated ring of rows, no lock, no I/O.
A writer thread drains the ring every `poll_period_s`, formats the rows as CSV (the SPEC §10
header order of `sim.flightlog.ordered_columns`, the runtime's own columns after), hands them
to the OS at once and `fsync`s at least every `flush_period_s`. So a SIGKILL loses nothing that
was drained (rows reach the page cache within `poll_period_s`), a power cut at most the last
`flush_period_s`, and `close()` (from a SIGTERM handler, as the runtime does) drains every row
appended before it. A full ring drops the new row and counts it: the loop is never blocked.

A full disk (or any write error) costs rows, never the file: rows go out whole, and a write
that fails part-way is cut back to the last whole row (`ftruncate` to the end of the rows
already written, and the next write starts there), the rows counted in `dropped_rows` and the
error in `write_errors`/`last_error`; the flight goes on and a later write succeeds once space
returns. A part is rotated only once the next one has its header, and `close()` never raises
on a disk error: a sidecar that cannot be rewritten keeps its first version (`complete:
false`) and the error is counted. So SIGTERM on a full disk still ends at once, and the CSV
reads back, every row whole.

Every flight gets a new file `flight-YYYYmmdd-HHMMSS-<n>.csv` (local time; `n` the first free
number) created with O_EXCL, so no file is ever overwritten; past `rotate_bytes` the log goes on
in `...-<n>-part2.csv` and so on, each part with its header and its own sidecar. The sidecar
`<part>.json` is written when the part opens (vehicle, policy, configuration, start time, as
given, plus `log`: part, columns, start) and rewritten atomically when it closes (rows, dropped
rows, end time, `complete: true`); `sim.flightlog.read_log` reads every part.

The ring is a single-producer single-consumer queue that relies on the GIL: only `append`
moves the head, only the writer thread moves the tail (CPython's int assignment is atomic).
"""

from __future__ import annotations

import datetime as dt
import errno
import json
import os
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from schema import to_plain
from sim.flightlog import ordered_columns, sidecar_path

CHUNK_ROWS = 8
"""Rows formatted per write: os.write releases the GIL between chunks, so the control loop
waits at most one chunk's formatting for the interpreter (~0.2 ms here for 40 columns)."""
NUMBER = "%.17g"
"""17 significant digits read back to the same double: nothing is lost on long flights."""


class BackgroundLogWriter:
    """Appends rows without blocking; a thread writes, flushes, fsyncs, rotates and finalises."""

    def __init__(self, log_dir: str | Path, columns: Sequence[str], sidecar: dict[str, Any],
                 flush_period_s: float = 1.0, rotate_bytes: int = 100 * 2**20, capacity: int = 4096,
                 poll_period_s: float = 0.1, now: dt.datetime | None = None):
        """`columns`: the names of `append`'s values, in that order (the file puts SPEC's first)."""
        if flush_period_s <= 0 or poll_period_s <= 0:
            raise ValueError(f"flush_period_s={flush_period_s!r} and poll_period_s={poll_period_s!r} "
                             "must be positive")
        if rotate_bytes < 1024:
            raise ValueError(f"rotate_bytes={rotate_bytes!r}: at least 1024 bytes per part")
        if capacity < 2:
            raise ValueError(f"capacity={capacity!r}: the ring needs at least 2 rows")
        self.input_columns = tuple(columns)
        if len(set(self.input_columns)) != len(self.input_columns):
            raise ValueError(f"duplicate column names in {list(self.input_columns)}")
        self.columns = tuple(ordered_columns(self.input_columns))
        self._order = np.array([self.input_columns.index(c) for c in self.columns])
        self._row_format = ",".join([NUMBER] * len(self.columns)) + "\n"
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.flush_period_s = flush_period_s
        self.poll_period_s = poll_period_s
        self.rotate_bytes = rotate_bytes
        self._sidecar = dict(sidecar)
        json.dumps(to_plain(self._sidecar))   # not serialisable: fail before any file exists
        self._ring = np.zeros((capacity, len(self.input_columns)))
        self._capacity = capacity
        self._head = 0                     # rows appended (moved by append only)
        self._tail = 0                     # rows taken by the writer (moved by the writer only)
        self.dropped_rows = 0
        self.rejected_rows = 0
        self.rows_written = 0
        self.write_errors = 0
        self.last_error: str | None = None
        self.parts: list[Path] = []
        self._closed = False
        self._stop = threading.Event()
        self._close_lock = threading.RLock()   # a signal handler may re-enter
        start = (now or dt.datetime.now()).astimezone()
        self.start_time = start
        self._stem = self._reserve_stem(start)
        self._part_rows = 0
        self._part_bytes = 0
        self._fd = self._open_part(1, self._first_fd)
        self._last_sync = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="flight-log", daemon=True)
        self._thread.start()

    # -- the hot path ---------------------------------------------------------------------------

    def append(self, values: Sequence[float]) -> bool:
        """Queue one row (values in `input_columns` order); False when dropped (ring full, closed)."""
        head = self._head
        if self._closed or head - self._tail >= self._capacity:
            self.dropped_rows += 1
            return False
        try:
            self._ring[head % self._capacity] = values
        except (ValueError, TypeError):          # wrong length or not numbers: counted, not raised
            self.rejected_rows += 1
            return False
        self._head = head + 1
        return True

    @property
    def rows_appended(self) -> int:
        return self._head

    @property
    def path(self) -> Path:
        """The part being written (the first part's name identifies the flight)."""
        return self.parts[-1]

    # -- the writer thread ----------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.wait(self.poll_period_s):
            try:
                self._drain()
                if time.monotonic() - self._last_sync >= self.flush_period_s:
                    self._sync()
            except Exception as exc:             # the writer must outlive any one failure
                self.write_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"

    def _drain(self) -> None:
        """Write every row appended so far, in chunks, rotating between chunks."""
        while True:
            tail, head = self._tail, self._head
            if tail == head:
                return
            end = min(head, tail + CHUNK_ROWS, (tail // self._capacity + 1) * self._capacity)
            block = self._ring[tail % self._capacity:(end - 1) % self._capacity + 1][:, self._order]
            text = "".join(self._row_format % tuple(row) for row in block.tolist()).encode()
            self._tail = end                     # the rows are copied out: their slots are free
            self._write(text, end - tail)

    def _write(self, data: bytes, rows: int) -> None:
        if self._part_rows and self._part_bytes + len(data) > self.rotate_bytes:
            try:
                self._rotate()
            except OSError as exc:               # no new part (disk full): stay in this one
                self.write_errors += 1
                self.last_error = f"{self.path}: rotation failed: {exc}"
        try:
            _write_all(self._fd, data)
        except OSError as exc:                   # disk full, I/O error: counted, rows lost
            self.write_errors += 1
            self.last_error = f"{self.path}: {exc.strerror or exc}"
            self.dropped_rows += rows
            self._cut_back()
            return
        self._part_bytes += len(data)
        self._part_rows += rows
        self.rows_written += rows

    def _cut_back(self) -> None:
        """Remove what a failed write left after the last whole row, and write on from there."""
        try:
            os.ftruncate(self._fd, self._part_bytes)
            os.lseek(self._fd, self._part_bytes, os.SEEK_SET)
        except OSError as exc:
            self.write_errors += 1
            self.last_error = f"{self.path}: cutting back to the last whole row: {exc.strerror or exc}"

    def _sync(self) -> None:
        try:
            os.fsync(self._fd)
        except OSError as exc:
            self.write_errors += 1
            self.last_error = f"{self.path}: fsync: {exc.strerror}"
        self._last_sync = time.monotonic()

    # -- files ----------------------------------------------------------------------------------

    def _reserve_stem(self, start: dt.datetime) -> str:
        """`flight-<stamp>-<n>`: the first n whose CSV and sidecar do not exist yet (created, O_EXCL)."""
        stamp = start.strftime("%Y%m%d-%H%M%S")
        for n in range(1, 10_000):
            stem = f"flight-{stamp}-{n}"
            try:
                self._first_fd = _claim(self.log_dir / f"{stem}.csv")
            except FileExistsError:
                continue
            return stem
        raise FileExistsError(f"{self.log_dir}: no free flight-{stamp}-<n>.csv name")

    def _part_path(self, number: int) -> Path:
        return self.log_dir / (f"{self._stem}.csv" if number == 1 else f"{self._stem}-part{number}.csv")

    def _header(self) -> bytes:
        return (",".join(self.columns) + "\n").encode()

    def _open_part(self, number: int, fd: int, header_written: bool = False) -> int:
        path = self._part_path(number)
        header = self._header()
        if not header_written:
            _write_all(fd, header)
        self.parts.append(path)
        self._part_number = number
        self._part_rows = 0
        self._part_bytes = len(header)
        self._part_start = time.time()
        try:
            self._write_sidecar(path, complete=False, exclusive=True)
        except OSError as exc:                   # the CSV carries on; its sidecar is missing
            self.write_errors += 1
            self.last_error = f"{sidecar_path(path)}: {exc.strerror or exc}"
        return fd

    def _rotate(self) -> None:
        """Go on in the next free part number; the current part is finished only once it exists."""
        number = self._part_number + 1
        while True:
            try:
                fd = _claim(self._part_path(number))
                break
            except FileExistsError:              # someone else's file: skip the number
                number += 1
        try:
            _write_all(fd, self._header())
        except OSError:                          # no room for a new part: give it back
            os.close(fd)
            os.unlink(self._part_path(number))
            raise
        self._finish_part(complete=True)
        self._fd = self._open_part(number, fd, header_written=True)

    def _finish_part(self, complete: bool) -> None:
        self._sync()
        os.close(self._fd)
        try:
            self._write_sidecar(self.path, complete=complete, exclusive=False)
        except OSError as exc:                   # disk full: the first sidecar stays
            self.write_errors += 1
            self.last_error = f"{sidecar_path(self.path)}: {exc.strerror or exc}"

    def _sidecar_content(self, path: Path, complete: bool) -> dict[str, Any]:
        log = {"part": self._part_number, "first_part": self.parts[0].name, "columns": list(self.columns),
               "start_time": dt.datetime.fromtimestamp(self._part_start).astimezone().isoformat(),
               "flight_start_time": self.start_time.isoformat(), "complete": complete,
               "rows": self._part_rows}
        if complete:
            log |= {"end_time": dt.datetime.now().astimezone().isoformat(),
                    "dropped_rows": self.dropped_rows, "rejected_rows": self.rejected_rows,
                    "write_errors": self.write_errors, "last_error": self.last_error}
        return self._sidecar | {"log": log}

    def _write_sidecar(self, path: Path, complete: bool, exclusive: bool) -> None:
        text = json.dumps(to_plain(self._sidecar_content(path, complete)), indent=2) + "\n"
        target = sidecar_path(path)
        if exclusive:                            # a new part: never replace someone's file
            fd = _create(target)
            try:
                os.write(fd, text.encode())
                os.fsync(fd)
            finally:
                os.close(fd)
            return
        temporary = target.with_name(target.name + ".tmp")
        try:
            with open(temporary, "w") as f:      # the final version replaces ours atomically
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(temporary, target)
        except OSError:
            temporary.unlink(missing_ok=True)
            raise

    # -- the end --------------------------------------------------------------------------------

    def close(self) -> None:
        """Drain every appended row, fsync, finalise the sidecar; safe to call twice, or from a signal."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True                  # later appends are counted as dropped
            self._stop.set()
            if self._thread is not threading.current_thread():
                self._thread.join()
            self._drain()
            self._finish_part(complete=True)

    def __enter__(self) -> BackgroundLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _write_all(fd: int, data: bytes) -> None:
    """Write all of `data` or raise OSError (a write that makes no progress is a full disk)."""
    view = memoryview(data)
    while view:
        try:
            written = os.write(fd, view)
        except InterruptedError:
            continue
        if written <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        view = view[written:]


def _create(path: Path) -> int:
    return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)


def _claim(csv_path: Path) -> int:
    """Create `csv_path` exclusively, refusing it (FileExistsError) when its sidecar name is taken."""
    fd = _create(csv_path)
    if sidecar_path(csv_path).exists():
        os.close(fd)
        os.unlink(csv_path)                      # the empty file we just made, nobody else's
        raise FileExistsError(sidecar_path(csv_path))
    return fd


