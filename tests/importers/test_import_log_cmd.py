"""`quad import-log` (tools.import_log_cmd): both formats end to end, help and bad input."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

from flightview.page import embedded_data
from sim.flightlog import read_log
from tools.import_log_cmd import add_arguments, run

sys.path.insert(0, str(Path(__file__).parent))
from test_nanobench_import import flying_rows, write_csv  # noqa: E402
from test_ulog_import import write_flight  # noqa: E402


def quad_import_log(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="quad import-log")
    add_arguments(parser)
    return run(parser.parse_args(argv))


def test_a_nanobench_csv_becomes_a_log_with_the_crazyflie_in_its_sidecar(tmp_path, capsys):
    rows = [{"t": 0.01 * k, "pz": 0.05, "motor_motor_m1": 0} for k in range(10)] + flying_rows(20)
    rows = [dict(r, t=100 + 0.01 * k) for k, r in enumerate(rows)]
    source = write_csv(tmp_path / "B0.csv", rows)
    assert quad_import_log(["--format", "nanobench", str(source), "--out", str(tmp_path / "b0.csv")]) == 0
    out = capsys.readouterr().out
    assert "imported 30 of 30 rows (0.29 s, 0 gap(s)" in out
    log = read_log(tmp_path / "b0.csv")
    assert log.sidecar["vehicle"]["name"] == "crazyflie21"
    assert log.sidecar["floor_height_m"] == pytest.approx(0.05)
    assert log["z"][0] == pytest.approx(0.0)


def test_the_import_writes_its_flight_page_beside_the_log_unless_told_not_to(tmp_path, capsys):
    source = write_csv(tmp_path / "B0.csv", flying_rows(20))
    assert quad_import_log(["--format", "nanobench", str(source), "--out", str(tmp_path / "b0.csv")]) == 0
    assert f"flight page written to {tmp_path / 'b0.html'}" in capsys.readouterr().out
    [log] = embedded_data((tmp_path / "b0.html").read_text())["logs"]
    assert log["name"] == "b0" and log["rows"] == 20 and log["description"].startswith("import, nanobench")
    assert quad_import_log(["--format", "nanobench", str(source), "--out", str(tmp_path / "c.csv"),
                            "--no-view"]) == 0
    assert not (tmp_path / "c.html").exists()


def test_an_explicit_floor_height_is_used_and_a_bad_one_is_refused(tmp_path):
    source = write_csv(tmp_path / "B0.csv", flying_rows(5, pz=1.0))
    assert quad_import_log(["--format", "nanobench", str(source), "--out", str(tmp_path / "a.csv"),
                            "--floor-height", "0.25"]) == 0
    assert read_log(tmp_path / "a.csv")["z"][0] == pytest.approx(-0.75)
    with pytest.raises(ValueError, match="--floor-height must be 'rest' or a height in metres, got 'low'"):
        quad_import_log(["--format", "nanobench", str(source), "--out", str(tmp_path / "b.csv"),
                         "--floor-height", "low"])


def test_a_ulog_becomes_a_log_and_the_dropped_rows_are_reported(tmp_path, capsys):
    source = write_flight(tmp_path / "flight.ulg")
    assert quad_import_log(["--format", "ulog", str(source), "--out", str(tmp_path / "f.csv")]) == 0
    out = capsys.readouterr().out
    assert "imported 95 of 101 rows" in out
    assert "dropped 4 row(s): no actuator_outputs sample within max_hold_s before" in out
    assert "optional columns: vbat, gyro, accelerometer" in out
    assert read_log(tmp_path / "f.csv").sidecar["command_unit"] == "pwm_us"


def test_the_quad_command_line_reports_a_missing_input_in_one_line(tmp_path, capsys):
    from tools.cli import COMMANDS, main
    if "import-log" not in COMMANDS:
        pytest.skip("import-log is not yet in tools.cli's table of subcommands")
    missing = tmp_path / "nothing.csv"
    code = main(["import-log", "--format", "nanobench", str(missing), "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert code == 2 and str(missing) in err and len(err.strip().splitlines()) == 1
