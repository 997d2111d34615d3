"""A stand-in for the flight runtime's logging: rows at a fixed rate into a BackgroundLogWriter.

Run as a separate process by tests/firmware/test_logwriter.py, which then sends SIGTERM or
SIGKILL. Row k holds t = 1 + k/rate and values computed from k, so the test can check every row.
Prints `appended K` after each row (K rows appended so far) and, on SIGTERM, closes the writer
the way the runtime does and prints `closed K PATH`.

usage: log_child.py LOG_DIR [RATE_HZ]
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from firmware_py.logwriter import BackgroundLogWriter  # noqa: E402

COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "m1", "m2", "m3", "m4", "mode", "tick_ms")


def row(k: int, rate_hz: float) -> list[float]:
    return [1.0 + k / rate_hz, k * 1e-3, -k * 1e-3, -1.0, 1.0, 0.0, 0.0, 0.0,
            400.0 + k % 7, 401.0, 402.0, 403.0, float(k % 5), 0.1]


def main() -> None:
    log_dir, rate_hz = sys.argv[1], float(sys.argv[2]) if len(sys.argv) > 2 else 250.0
    writer = BackgroundLogWriter(log_dir, COLUMNS, {"vehicle": "test", "policy": {"task": "hover"}})

    def on_sigterm(signum, frame):
        writer.close()
        sys.stdout.write(f"\nclosed {writer.rows_appended} {writer.parts[0]}\n")   # on a line of its own,
        sys.stdout.flush()                       # even when the signal cut an `appended` line
        sys.exit(0)

    signal.signal(signal.SIGTERM, on_sigterm)
    print(f"started {writer.parts[0]}", flush=True)
    start, k = time.monotonic(), 0
    while True:
        writer.append(row(k, rate_hz))
        k += 1
        sys.stdout.write(f"appended {writer.rows_appended}\n")          # one write: one whole line
        sys.stdout.flush()
        delay = start + k / rate_hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)


if __name__ == "__main__":
    main()
