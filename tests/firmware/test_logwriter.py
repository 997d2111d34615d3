"""The background flight-log writer: SPEC §10 files that survive SIGTERM and SIGKILL, new file per
flight, rotation, never an overwrite (firmware_py.logwriter)."""

from __future__ import annotations

import datetime as dt
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from firmware_py.logwriter import BackgroundLogWriter
from sim.flightlog import REQUIRED, read_log

CHILD = Path(__file__).parent / "peers" / "log_child.py"
RATE_HZ = 250.0
EXTRA = ("mode", "tick_ms")
NOON = dt.datetime(2024, 5, 17, 12, 0, 0)


def child_row(k):
    """What tests/firmware/peers/log_child.py writes in row k."""
    return {"t": 1.0 + k / RATE_HZ, "x": k * 1e-3, "m1": 400.0 + k % 7, "mode": (k % 5) * 1.0}


def assert_rows_are_the_first(log, count):
    k = np.arange(count)
    for name, values in child_row(k).items():
        np.testing.assert_array_equal(log[name], values, err_msg=name)


def start_child(log_dir):
    child = subprocess.Popen([sys.executable, str(CHILD), str(log_dir), str(RATE_HZ)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = child.stdout.readline()
    assert first.startswith("started "), first + child.stderr.read()
    return child, Path(first.split(" ", 1)[1].strip())


def last_count(lines):
    """The K of the last complete `appended K` line."""
    return max(int(line.split()[1]) for line in lines if line.startswith("appended ") and
               line.split()[1].isdigit())


def appended_until(child, rows):
    """Read the child's progress until it has appended `rows` rows; the last count seen."""
    count = 0
    while count < rows:
        line = child.stdout.readline()
        assert line, child.stderr.read()
        count = int(line.split()[1])
    return count


def spec_columns():
    return list(REQUIRED) + list(EXTRA)


def row_values(k):
    return [float(k), k * 0.5, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, 400.0, 400.0, 400.0, 400.0, 2.0, 0.125]


def test_sigterm_leaves_a_complete_file_with_every_row_appended_before_the_handler(tmp_path):
    child, path = start_child(tmp_path)
    appended_until(child, 150)
    child.send_signal(signal.SIGTERM)
    out, err = child.communicate(timeout=20)
    assert child.returncode == 0, err
    closed = [line for line in out.splitlines() if line.startswith("closed ")]
    assert closed, out[-500:]
    count = int(closed[-1].split()[1])
    log = read_log(path)
    assert len(log) == count >= 150 and not log.truncated_last_row
    assert_rows_are_the_first(log, count)
    assert log.sidecar["log"]["complete"] is True and log.sidecar["log"]["rows"] == count
    assert log.sidecar["log"]["dropped_rows"] == 0
    assert log.sidecar["vehicle"] == "test" and log.sidecar["policy"] == {"task": "hover"}


def test_sigkill_leaves_a_parseable_file_missing_at_most_the_last_second(tmp_path):
    child, path = start_child(tmp_path)
    seen = appended_until(child, 2 * int(RATE_HZ))             # two seconds of flight
    child.kill()
    out, _ = child.communicate(timeout=20)
    # the child goes on appending while its progress lines wait in the pipe: the last count it
    # printed before the kill, not the one read before it, is what it had appended
    count = last_count([f"appended {seen}", *out.splitlines()])
    log = read_log(path)                                       # a cut last row is tolerated
    assert count - int(RATE_HZ) <= len(log) <= count
    assert_rows_are_the_first(log, len(log))
    assert log.sidecar["log"]["complete"] is False             # the start-time sidecar is there


def test_header_puts_spec_columns_first_and_rows_follow_the_callers_order(tmp_path):
    columns = ["mode", "m4", "m3", "m2", "m1", "qz", "qy", "qx", "qw", "z", "y", "x", "t", "vbat"]
    with BackgroundLogWriter(tmp_path, columns, {}, now=NOON) as writer:
        writer.append([3.0, 4.0, 3.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0, -1.0, 0.25, 0.5, 10.0, 12.6])
        writer.append([3.0, 4.0, 3.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0, -1.0, 0.25, 0.5, 10.02, 12.5])
    header = writer.path.read_text().splitlines()[0].split(",")
    assert header == list(REQUIRED) + ["vbat", "mode"]
    log = read_log(writer.path)
    assert list(log.t) == [10.0, 10.02] and list(log["m4"]) == [4.0, 4.0]
    assert list(log["vbat"]) == [12.6, 12.5]
    assert writer.path.name == "flight-20240517-120000-1.csv"


def test_full_precision_survives_the_round_trip(tmp_path):
    t0 = 9_876_543.210987654                                  # a monotonic clock after 114 days
    with BackgroundLogWriter(tmp_path, spec_columns(), {}) as writer:
        for k in range(3):
            writer.append([t0 + k * 0.004] + row_values(k)[1:])
    assert list(read_log(writer.path).t) == [t0, t0 + 0.004, t0 + 0.008]


def test_each_flight_gets_a_new_file_and_an_existing_one_is_never_overwritten(tmp_path):
    taken = tmp_path / "flight-20240517-120000-1.csv"
    taken.write_text("not ours\n")
    first = BackgroundLogWriter(tmp_path, spec_columns(), {"n": 1}, now=NOON)
    second = BackgroundLogWriter(tmp_path, spec_columns(), {"n": 2}, now=NOON)
    for writer in (first, second):
        writer.append(row_values(0))
        writer.append(row_values(1))
        writer.close()
    assert taken.read_text() == "not ours\n"
    assert first.path.name == "flight-20240517-120000-2.csv"
    assert second.path.name == "flight-20240517-120000-3.csv"
    assert [read_log(w.path).sidecar["n"] for w in (first, second)] == [1, 2]


def test_rotation_continues_in_numbered_parts_each_readable_with_its_sidecar(tmp_path):
    writer = BackgroundLogWriter(tmp_path, spec_columns(), {"vehicle": "v"}, rotate_bytes=4096,
                                 poll_period_s=0.01, now=NOON)
    for k in range(400):
        writer.append(row_values(k))
        if k % 40 == 39:
            time.sleep(0.03)                                  # let the writer drain in chunks
    writer.close()
    assert len(writer.parts) >= 3
    assert writer.parts[1].name == "flight-20240517-120000-1-part2.csv"
    logs = [read_log(p) for p in writer.parts]
    t = np.concatenate([log.t for log in logs])
    np.testing.assert_array_equal(t, np.arange(400.0))
    for number, (path, log) in enumerate(zip(writer.parts, logs), start=1):
        assert path.stat().st_size <= 4096 + 32 * 80
        assert log.sidecar["log"]["part"] == number and log.sidecar["log"]["complete"] is True
        assert log.sidecar["log"]["rows"] == len(log) and log.sidecar["vehicle"] == "v"


def test_a_full_ring_drops_and_counts_rows_instead_of_blocking(tmp_path):
    writer = BackgroundLogWriter(tmp_path, spec_columns(), {}, capacity=8, poll_period_s=60)
    accepted = [writer.append(row_values(k)) for k in range(20)]
    assert accepted == [True] * 8 + [False] * 12 and writer.dropped_rows == 12
    writer.close()
    log = read_log(writer.path)
    assert list(log.t) == [float(k) for k in range(8)]
    assert log.sidecar["log"]["dropped_rows"] == 12


def test_a_bad_row_is_rejected_and_counted_and_an_append_after_close_is_dropped(tmp_path):
    writer = BackgroundLogWriter(tmp_path, spec_columns(), {})
    assert writer.append(row_values(0)) and writer.append(row_values(1))
    assert not writer.append([1.0, 2.0])                       # too short
    assert not writer.append(["x"] * len(spec_columns()))      # not numbers
    writer.close()
    writer.close()                                             # twice is fine
    assert not writer.append(row_values(2))
    assert (writer.rejected_rows, writer.dropped_rows) == (2, 1)
    assert len(read_log(writer.path)) == 2


def test_append_is_cheap_enough_for_the_hot_path(tmp_path):
    writer = BackgroundLogWriter(tmp_path, spec_columns(), {}, capacity=8192)
    values = row_values(1)
    start = time.perf_counter()
    for _ in range(2000):
        writer.append(values)
    per_row_us = (time.perf_counter() - start) / 2000 * 1e6
    writer.close()
    assert writer.rows_written == 2000
    assert per_row_us < 50, per_row_us                          # ~2 us here


def test_a_sidecar_that_is_not_json_fails_at_start_and_missing_columns_are_named(tmp_path):
    with pytest.raises(TypeError, match="object"):
        BackgroundLogWriter(tmp_path / "a", spec_columns(), {"bad": object()})
    with pytest.raises(ValueError, match="m4"):
        BackgroundLogWriter(tmp_path / "b", [c for c in spec_columns() if c != "m4"], {})


def test_the_sidecar_records_start_time_columns_and_serialises_numpy_and_paths(tmp_path):
    sidecar = {"config": {"log_dir": tmp_path, "gains": np.array([1.0, 2.0])}, "seed": np.int64(3)}
    with BackgroundLogWriter(tmp_path, spec_columns(), sidecar, now=NOON) as writer:
        start = json.loads(writer.path.with_suffix(".json").read_text())
        assert start["log"]["complete"] is False
        writer.append(row_values(0))
        writer.append(row_values(1))
    final = json.loads(writer.path.with_suffix(".json").read_text())
    assert final["config"] == {"log_dir": str(tmp_path), "gains": [1.0, 2.0]} and final["seed"] == 3
    assert final["log"]["columns"] == spec_columns()
    assert final["log"]["flight_start_time"].startswith("2024-05-17T12:00:00")
    assert final["log"]["complete"] is True and "end_time" in final["log"]


def test_taken_part_and_sidecar_names_are_skipped_not_overwritten(tmp_path):
    (tmp_path / "flight-20240517-120000-1.json").write_text("{}")         # a sidecar without its log
    (tmp_path / "flight-20240517-120000-2-part2.csv").write_text("mine\n")
    writer = BackgroundLogWriter(tmp_path, spec_columns(), {}, rotate_bytes=2048, poll_period_s=0.01,
                                 now=NOON)
    for k in range(100):
        writer.append(row_values(k))
        if k % 10 == 9:
            time.sleep(0.02)
    writer.close()
    assert writer.parts[0].name == "flight-20240517-120000-2.csv"
    assert writer.parts[1].name == "flight-20240517-120000-2-part3.csv"
    assert (tmp_path / "flight-20240517-120000-1.json").read_text() == "{}"
    assert (tmp_path / "flight-20240517-120000-2-part2.csv").read_text() == "mine\n"
    assert not (tmp_path / "flight-20240517-120000-1.csv").exists()
    total = sum(len(read_log(p)) for p in writer.parts)
    assert total == 100 and writer.write_errors == 0


def test_a_full_disk_costs_rows_never_a_half_row_and_close_still_finishes_at_once(small_disk, fill_disk):
    filler = fill_disk(small_disk, leave_bytes=16 * 1024)
    writer = BackgroundLogWriter(small_disk / "logs", spec_columns(), {"kind": "test"}, poll_period_s=0.01)
    for k in range(2000):                                   # ~150 kB of rows into ~16 kB of room
        writer.append(row_values(k + 1 / 3))
        if k % 50 == 0:
            time.sleep(0.005)
    time.sleep(0.1)
    assert writer.write_errors > 0 and writer.dropped_rows > 0 and "No space left" in writer.last_error
    filler.unlink()                                         # space returns: rows go out again
    for k in range(2000, 2010):
        writer.append(row_values(k + 1 / 3))
    started = time.monotonic()
    writer.close()
    assert time.monotonic() - started < 0.5
    text = writer.path.read_text()
    assert text.endswith("\n")
    lines = text.splitlines()
    assert all(len(line.split(",")) == len(writer.columns) for line in lines)   # every row whole
    log = read_log(writer.path)
    assert len(log) == writer.rows_written == len(lines) - 1
    assert writer.rows_written + writer.dropped_rows == 2010
    np.testing.assert_array_equal(log["t"][-10:], np.arange(2000, 2010) + 1 / 3)  # after the space returned


def test_a_disk_full_at_close_leaves_the_first_sidecar_and_no_temporary_file(small_disk, fill_disk):
    writer = BackgroundLogWriter(small_disk / "logs", spec_columns(), {"kind": "test"}, poll_period_s=0.01)
    writer.append(row_values(1))
    writer.append(row_values(2))
    time.sleep(0.05)
    fill_disk(small_disk, leave_bytes=0)
    writer.close()                                          # does not raise
    sidecar = json.loads(writer.path.with_suffix(".json").read_text())
    assert sidecar["log"]["complete"] is False and writer.write_errors >= 1
    assert not list((small_disk / "logs").glob("*.tmp"))
    assert len(read_log(writer.path)) == 2
