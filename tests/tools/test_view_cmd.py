"""`quad view` (tools.view_cmd) and the page the other commands write beside their outputs."""

from __future__ import annotations

import pytest

from flightview.page import embedded_data
from sim.vehicle import bundled_vehicle
from tools.cli import main


def data_of(page) -> dict:
    return embedded_data(page.read_text())


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("view")
    assert main(["simulate", "--vehicle", str(bundled_vehicle("thesis")), "--trajectory", "liftoff",
                 "--period", "0.1", "--out", str(folder / "lift.csv")]) == 0
    return folder


def test_simulate_writes_the_page_of_its_log_beside_it(simulated):
    data = data_of(simulated / "lift.html")
    assert [log["name"] for log in data["logs"]] == ["lift"]
    assert data["title"] == "thesis-quad: liftoff, pid"
    assert data["logs"][0]["waypoints"] == [[0.0, 0.0, 1.0]]               # (0, 0, -1) NED: 1 m up


def test_simulate_with_no_view_writes_no_page(tmp_path):
    assert main(["simulate", "--vehicle", str(bundled_vehicle("thesis")), "--trajectory", "liftoff",
                 "--period", "0.5", "--out", str(tmp_path / "f.csv"), "--no-view"]) == 0
    assert (tmp_path / "f.csv").exists() and not (tmp_path / "f.html").exists()


def test_view_overlays_the_logs_given_and_says_where_the_page_went(simulated, tmp_path, capsys):
    other = tmp_path / "again.csv"
    other.write_text((simulated / "lift.csv").read_text())
    out = tmp_path / "sub" / "both.html"
    assert main(["view", str(simulated / "lift.csv"), str(other), "--out", str(out), "--title", "two"]) == 0
    assert f"2 log(s) drawn; page written to {out}" in capsys.readouterr().out
    data = data_of(out)
    assert data["title"] == "two" and [log["name"] for log in data["logs"]] == ["lift", "again"]


@pytest.mark.parametrize(("argv", "message"), [
    (["--max-points", "1"], "--max-points 1: a line needs at least 2 points"),
    (["--out", "{folder}"], "is a folder"),
    (["--out", "{folder}/lift.csv"], "the same file as the input"),
])
def test_view_refuses_bad_options_with_exit_2_naming_them(simulated, capsys, argv, message):
    args = ["view", str(simulated / "lift.csv"), "--out", str(simulated / "x.html")]
    args += [a.format(folder=simulated) for a in argv]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not (simulated / "x.html").exists()


def test_view_of_a_file_that_is_not_a_flight_log_names_it(tmp_path, capsys):
    bad = tmp_path / "notes.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(["view", str(bad), "--out", str(tmp_path / "p.html")]) == 2
    assert f"{bad}: missing required column(s)" in capsys.readouterr().err
