"""The SPEC §10 flight log: writing, reading back and rejecting bad files (sim.flightlog)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.flightlog import (
    OPTIONAL,
    REQUIRED,
    FlightLogError,
    FlightLogWriter,
    read_log,
    sidecar_path,
    write_log,
)

HEADER = ",".join(REQUIRED)


def good_row(t: float) -> str:
    return f"{t},0.1,0.2,-1,1,0,0,0,588,588,588,588"


def write_text_log(tmp_path, lines: list[str], name: str = "bad.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def some_columns(k: int = 25) -> dict[str, np.ndarray]:
    """Columns given out of SPEC order, with optional and unknown ones mixed in."""
    rng = np.random.default_rng(5)
    t = np.arange(k) * 0.02 + 1234.5
    cols = {"target_x": rng.normal(size=k), "m3": rng.uniform(100, 750, k), "vbat": 16.0 - t * 1e-3}
    for name in REQUIRED:
        if name not in cols:
            cols[name] = t if name == "t" else rng.normal(size=k)
    cols["gz"] = rng.normal(size=k)
    cols["mode"] = np.full(k, 2.0)
    return cols


def test_write_then_read_log_round_trips_columns_values_and_sidecar(tmp_path):
    cols = some_columns()
    sidecar = {"kind": "simulated", "vehicle": {"name": "thesis-quad"}, "control_period_s": 0.02,
               "gains": np.array([1.5, 2.0])}
    path = write_log(tmp_path / "flight.csv", cols, sidecar)
    log = read_log(path)
    assert set(log.columns) == set(cols)
    for name, values in cols.items():
        np.testing.assert_allclose(log[name], values, rtol=1e-9, atol=1e-12, err_msg=name)
    assert len(log) == 25
    assert log.sidecar == {**sidecar, "gains": [1.5, 2.0]}
    np.testing.assert_array_equal(log.position, log.stack(["x", "y", "z"]))
    assert log.motors.shape == (25, 4) and log.quaternion.shape == (25, 4)


def test_write_log_puts_required_columns_first_then_optional_then_the_rest_as_given(tmp_path):
    path = write_log(tmp_path / "flight.csv", some_columns(), {})
    header = path.read_text().splitlines()[0].split(",")
    assert header[:len(REQUIRED)] == list(REQUIRED)
    assert header[len(REQUIRED):] == ["vbat", "gz", "target_x", "mode"]
    assert [c for c in header if c in OPTIONAL] == ["vbat", "gz"]


def test_the_sidecar_is_a_json_file_beside_the_log(tmp_path):
    path = write_log(tmp_path / "sub" / "flight.csv", some_columns(), {"start_time_unix": 1.5})
    assert sidecar_path(path) == tmp_path / "sub" / "flight.json"
    assert json.loads((tmp_path / "sub" / "flight.json").read_text()) == {"start_time_unix": 1.5}


def test_write_log_refuses_columns_without_a_required_one(tmp_path):
    cols = some_columns()
    del cols["qz"]
    with pytest.raises(FlightLogError, match="qz"):
        write_log(tmp_path / "flight.csv", cols, {})


def test_read_log_without_sidecar_gives_an_empty_sidecar(tmp_path):
    path = write_text_log(tmp_path, [HEADER, good_row(0.0), good_row(0.02)], "plain.csv")
    assert read_log(path).sidecar == {}


def test_read_log_rejects_a_missing_required_column_naming_it_and_the_file(tmp_path):
    header = HEADER.replace(",qy", "")
    path = write_text_log(tmp_path, [header, "0,0,0,0,1,0,0,588,588,588,588",
                                     "0.02,0,0,0,1,0,0,588,588,588,588"], "noqy.csv")
    with pytest.raises(FlightLogError) as err:
        read_log(path)
    message = str(err.value)
    assert str(path) in message
    assert "missing required column" in message and "qy" in message


def test_read_log_rejects_time_that_does_not_increase_naming_the_row(tmp_path):
    # Rows are counted as lines of the file: the header is row 1, the first data row row 2.
    lines = [HEADER, good_row(0.0), good_row(0.02), good_row(0.04), good_row(0.04), good_row(0.08)]
    path = write_text_log(tmp_path, lines, "stuck.csv")
    with pytest.raises(FlightLogError) as err:
        read_log(path)
    message = str(err.value)
    assert str(path) in message
    assert "time is not increasing at row 5" in message


def test_read_log_rejects_time_that_goes_back(tmp_path):
    lines = [HEADER, good_row(0.0), good_row(0.02), good_row(0.01)]
    with pytest.raises(FlightLogError, match="time is not increasing at row 4"):
        read_log(write_text_log(tmp_path, lines, "back.csv"))


def test_read_log_shows_the_offending_times_as_plain_numbers(tmp_path):
    lines = [HEADER, good_row(0.0), good_row(0.04), good_row(0.04)]
    with pytest.raises(FlightLogError) as err:
        read_log(write_text_log(tmp_path, lines, "stuck.csv"))
    assert "np.float64" not in str(err.value)
    assert "0.04 after 0.04" in str(err.value)


def test_read_log_rejects_a_value_that_is_not_a_number(tmp_path):
    lines = [HEADER, good_row(0.0), "0.02,0.1,abc,-1,1,0,0,0,588,588,588,588", good_row(0.04)]
    path = write_text_log(tmp_path, lines, "word.csv")
    with pytest.raises(FlightLogError) as err:
        read_log(path)
    message = str(err.value)
    assert str(path) in message
    assert "not a number" in message and "'abc'" in message


def test_read_log_rejects_an_empty_required_value_naming_column_and_row(tmp_path):
    lines = [HEADER, good_row(0.0), good_row(0.02), "0.04,0.1,0.2,-1,1,0,0,0,588,,588,588"]
    path = write_text_log(tmp_path, lines, "gap.csv")
    with pytest.raises(FlightLogError) as err:
        read_log(path)
    assert str(path) in str(err.value)
    assert "column m2 is not finite at row 4" in str(err.value)


@pytest.mark.parametrize("data_rows", [0, 1])
def test_read_log_rejects_too_few_rows(tmp_path, data_rows):
    lines = [HEADER] + [good_row(0.02 * i) for i in range(data_rows)]
    path = write_text_log(tmp_path, lines, "short.csv")
    with pytest.raises(FlightLogError) as err:
        read_log(path)
    assert str(path) in str(err.value)
    assert f"{data_rows} data row(s)" in str(err.value) and "at least 2" in str(err.value)


def test_read_log_rejects_an_empty_file_and_a_missing_file(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(FlightLogError, match="empty file"):
        read_log(empty)
    with pytest.raises(FlightLogError, match="cannot be read") as err:
        read_log(tmp_path / "nowhere.csv")
    assert "nowhere.csv" in str(err.value)


def test_read_log_rejects_a_row_with_too_few_values_naming_the_row(tmp_path):
    lines = [HEADER, good_row(0.0), "0.02,0.1,0.2,-1,1,0,0,0,588,588,588", good_row(0.04)]
    path = write_text_log(tmp_path, lines, "ragged.csv")
    with pytest.raises(FlightLogError) as err:
        read_log(path)
    assert str(path) in str(err.value)
    assert "row 3 has 11 values, header has 12" in str(err.value)


def test_rows_are_on_disk_before_the_writer_is_closed(tmp_path):
    path = tmp_path / "live.csv"
    columns = list(REQUIRED) + ["mode"]
    writer = FlightLogWriter(path, columns, {"kind": "measured"})
    try:
        rows = np.array([[0.02 * k, 0.1, 0.2, -1.0, 1, 0, 0, 0, 500, 510, 520, 530, 2]
                         for k in range(3)])
        writer.write_rows(rows[:1])
        writer.write_rows(rows[1:])
        # As if the writing process had been killed now: another reader sees every row.
        log = read_log(path)
        assert len(log) == 3
        np.testing.assert_allclose(log.motors, rows[:, 8:12])
        np.testing.assert_allclose(log["mode"], 2.0)
        assert log.sidecar == {"kind": "measured"}
    finally:
        writer.close()
