"""`quad discrepancy` checks every argument and --out before any work, naming what is wrong.

Each bad input must fail at once: the analysis (minutes on a real log) is replaced by a
function that fails the test if it is ever reached.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys

import pytest

import tools.discrepancy_cmd as cmd
from sim.errors import ConfigError
from sim.flightlog import FlightLogError, sidecar_path
from sim.vehicle import bundled_vehicle

THESIS = str(bundled_vehicle("thesis"))


def quad_discrepancy(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="quad discrepancy")
    cmd.add_arguments(parser)
    return cmd.run(parser.parse_args(list(argv)))


@pytest.fixture(autouse=True)
def no_analysis(monkeypatch):
    def analyse(*args, **kwargs):
        raise AssertionError("the analysis ran before the bad input was found")
    monkeypatch.setattr(cmd, "analyse", analyse)


@pytest.fixture
def log(synthetic_log, tmp_path):
    """A good log (and its sidecar) in a folder of its own."""
    src = synthetic_log(None, {}, "square_z_30s").path
    shutil.copy(src, tmp_path / "flight.csv")
    shutil.copy(sidecar_path(src), sidecar_path(tmp_path / "flight.csv"))
    return str(tmp_path / "flight.csv")


def test_an_out_under_a_file_fails_at_once_naming_the_file(log, tmp_path):
    blocker = tmp_path / "notes.txt"
    blocker.write_text("a file")
    with pytest.raises(ValueError, match=f"{blocker}.*is a file"):
        quad_discrepancy(log, "--vehicle", THESIS, "--out", str(blocker / "deeper" / "out"))


def test_an_out_that_is_a_file_fails_at_once(log, tmp_path):
    blocker = tmp_path / "report"
    blocker.write_text("a file")
    with pytest.raises(ValueError, match="is a file, not a folder"):
        quad_discrepancy(log, "--vehicle", THESIS, "--out", str(blocker))


@pytest.mark.skipif(sys.platform != "linux", reason="/proc is Linux's")
def test_an_out_where_nothing_can_be_written_fails_at_once():
    with pytest.raises(ValueError, match="cannot write in /proc"):
        quad_discrepancy(__file__, "--vehicle", THESIS, "--out", "/proc/quadrl-discrepancy-out")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root may write anywhere")
def test_an_out_in_a_read_only_folder_fails_at_once(log, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(ValueError, match="cannot write in"):
            quad_discrepancy(log, "--vehicle", THESIS, "--out", str(locked / "out"))
    finally:
        locked.chmod(0o700)


def test_an_out_whose_report_would_overwrite_the_vehicle_is_refused(log, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    vehicle = out / "vehicle_extended.yaml"
    shutil.copy(THESIS, vehicle)
    with pytest.raises(FlightLogError, match="overwrite"):
        quad_discrepancy(log, "--vehicle", str(vehicle), "--out", str(out))


def test_a_missing_log_fails_naming_it(tmp_path):
    missing = tmp_path / "nope.csv"
    with pytest.raises(FlightLogError, match=f"{missing}: cannot be read"):
        quad_discrepancy(str(missing), "--vehicle", THESIS, "--out", str(tmp_path / "o"))


def test_a_missing_test_log_fails_before_the_analysis_not_after_it(log, tmp_path):
    missing = tmp_path / "later.csv"
    with pytest.raises(FlightLogError, match=f"{missing}"):
        quad_discrepancy(log, "--test", str(missing), "--vehicle", THESIS, "--out", str(tmp_path / "o"))


def test_a_malformed_log_fails_naming_it(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y\n0,1,2\n")
    with pytest.raises(FlightLogError, match=f"{bad}: missing required column"):
        quad_discrepancy(str(bad), "--vehicle", THESIS, "--out", str(tmp_path / "o"))


@pytest.mark.parametrize("text, key", [("name: [\n", "<file>"), ("- just\n- a list\n", "<top level>"),
                                       (None, "<file>")], ids=["bad YAML", "not a mapping", "missing"])
def test_a_missing_or_malformed_vehicle_fails_naming_it(log, tmp_path, text, key):
    vehicle = tmp_path / "vehicle.yaml"
    if text is not None:
        vehicle.write_text(text)
    with pytest.raises(ConfigError, match=f"{vehicle}: {key}"):
        quad_discrepancy(log, "--vehicle", str(vehicle), "--out", str(tmp_path / "o"))


def test_a_log_given_twice_is_refused(log, tmp_path):
    with pytest.raises(ValueError, match="given twice"):
        quad_discrepancy(log, log, "--vehicle", THESIS, "--out", str(tmp_path / "o"))


@pytest.mark.parametrize("flag, value", [("--block", "nan"), ("--block", "0"), ("--min-gain", "inf"),
                                         ("--min-gain", "-0.1"), ("--floor-clearance", "nan"),
                                         ("--refine", "-1")])
def test_a_bad_number_is_refused_naming_the_option(log, tmp_path, flag, value):
    with pytest.raises(ValueError, match=f"{flag} {value}"):
        quad_discrepancy(log, "--vehicle", THESIS, "--out", str(tmp_path / "o"), flag, value)


def test_nothing_is_written_when_an_input_is_bad(tmp_path):
    out = tmp_path / "o"
    with pytest.raises(FlightLogError):
        quad_discrepancy(str(tmp_path / "nope.csv"), "--vehicle", THESIS, "--out", str(out))
    assert not out.exists()
