"""`quad discrepancy` (tools.discrepancy_cmd): its files, its help, and clear errors for bad input."""

from __future__ import annotations

import argparse
import csv
import json

import pytest

from flightview.page import embedded_data
from sim.effects import CATALOGUE
from sim.flightlog import FlightLogError
from sim.vehicle import bundled_vehicle, load_vehicle
from tools.discrepancy_cmd import add_arguments, run

THESIS = str(bundled_vehicle("thesis"))
SPEC_KEYS = ("cause", "params", "gain", "metric", "nominal", "extended", "candidates")


def quad_discrepancy(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="quad discrepancy")
    add_arguments(parser)
    return run(parser.parse_args(list(argv)))


@pytest.fixture(scope="module")
def written(synthetic_log, tmp_path_factory, cli_analysed):
    log = synthetic_log("motor_lag", {"tau_s": 0.06}, "square_z_30s")
    out = tmp_path_factory.mktemp("out")
    assert quad_discrepancy(str(log.path), "--vehicle", THESIS, "--out", str(out)) == 0
    return out


def test_it_writes_the_spec_report_the_summary_the_extended_vehicle_and_the_plots(written):
    report = json.loads((written / "report.json").read_text())
    assert list(report)[:len(SPEC_KEYS)] == list(SPEC_KEYS)
    assert report["cause"] == "motor_lag" and report["params"]["tau_s"] == pytest.approx(0.06, rel=0.15)
    assert 0 < report["gain"] < 1
    assert report["extended"]["pos_rmse_m"] < report["nominal"]["pos_rmse_m"]
    assert set(report["nominal"]) == {"pos_rmse_m", "att_rmse_rad"}
    for candidate in report["candidates"]:
        assert set(candidate) == {"effect", "params", "gain", "score"}
    assert {c["effect"] for c in report["candidates"]} == set(CATALOGUE)   # the whole vocabulary
    vehicle = load_vehicle(written / "vehicle_extended.yaml")
    assert vehicle.effects.motor_lag.tau_s == pytest.approx(report["params"]["tau_s"])
    summary = (written / "summary.md").read_text()
    assert "motor_lag" in summary and "gain" in summary
    pngs = sorted(p.name for p in written.glob("residuals_*.png"))
    assert "residuals_motor_lag.png" in pngs and "residuals_drag.png" in pngs and len(pngs) >= 8
    assert (written / "unexplained.png").stat().st_size > 10_000     # what is left, per axis


def test_it_writes_the_flight_page_of_its_logs(written):
    [log] = embedded_data((written / "flight.html").read_text())["logs"]
    assert log["description"].startswith("simulated") and log["rows"] > 1000


def _rewrite(src, dst, transform):
    with open(src, newline="") as f:
        rows = list(csv.reader(f))
    rows = transform(rows)
    with open(dst, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    return str(dst)


def test_a_log_without_motor_columns_is_refused_naming_the_column(synthetic_log, tmp_path):
    log = synthetic_log(None, {}, "square_z_30s")
    bad = _rewrite(log.path, tmp_path / "nom4.csv", lambda rows: [r[:11] + r[12:] for r in rows])
    with pytest.raises(FlightLogError, match="m4"):
        quad_discrepancy(bad, "--vehicle", THESIS, "--out", str(tmp_path / "o"))


def test_time_that_goes_backwards_is_refused_naming_the_row(synthetic_log, tmp_path):
    log = synthetic_log(None, {}, "square_z_30s")

    def swap(rows):
        rows[10], rows[11] = rows[11], rows[10]
        return rows
    bad = _rewrite(log.path, tmp_path / "back.csv", swap)
    with pytest.raises(FlightLogError, match="not increasing at row"):
        quad_discrepancy(bad, "--vehicle", THESIS, "--out", str(tmp_path / "o"))


def test_too_short_a_flight_is_refused(synthetic_log, tmp_path):
    log = synthetic_log(None, {}, "square_z_30s")
    short = _rewrite(log.path, tmp_path / "short.csv", lambda rows: rows[:120])
    with pytest.raises(ValueError, match="too short a flight"):
        quad_discrepancy(short, "--vehicle", THESIS, "--out", str(tmp_path / "o"))


def test_a_vehicle_whose_actuator_units_do_not_match_the_log_is_refused(synthetic_log, tmp_path):
    log = synthetic_log(None, {}, "square_z_30s")
    with pytest.raises(ValueError, match="units"):
        quad_discrepancy(str(log.path), "--vehicle", str(bundled_vehicle("crazyflie21")),
                         "--out", str(tmp_path / "o"))
    assert not (tmp_path / "o" / "report.json").exists()


def test_help_explains_every_option_with_an_example(capsys):
    parser = argparse.ArgumentParser(prog="quad discrepancy", description=run.__module__)
    add_arguments(parser)
    import tools.discrepancy_cmd as cmd
    assert "example:" in cmd.__doc__
    for action in parser._actions:
        assert action.help, action.dest
