"""flightview.payload and flightview.page: what the page carries, and the files it refuses."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from flightview_logs import WAYPOINTS, write_imported, write_sitl

from flightview.page import ViewConfig, embedded_data, read_flights, write_page
from flightview.payload import payload
from sim.flightlog import FlightLogError


def panel_ids(data: dict) -> dict[str, list[str]]:
    return {g["title"]: [p["id"] for p in g["panels"]] for g in data["groups"]}


def test_a_sitl_log_is_paired_with_its_truth_and_shows_modes_waypoints_and_the_estimate(sitl_log):
    [flight] = read_flights([sitl_log])
    assert flight.truth is not None and flight.truth.path == sitl_log.parent.parent / "truth.csv"
    data = payload([flight], 2000, "t")
    [log] = data["logs"]
    assert log["waypoints"] == [[n, e, -d] for n, e, d in WAYPOINTS.tolist()]       # altitude up
    assert [m[2] for m in log["modes"]] == ["DISARMED", "ARMED", "FLYING", "FAILSAFE"]
    assert log["modes"][0][:2] == [0.0, pytest.approx(0.4)] and log["modes"][-1][1] == pytest.approx(11.98)
    assert panel_ids(data) == {
        "Position (NED)": ["x", "y", "z"], "Attitude": ["roll", "pitch", "yaw"],
        "Motors": ["m1", "m2", "m3", "m4"],
        "Estimate against truth": ["est_error", "est_u", "est_v", "est_w", "est_p", "est_q", "est_r"]}
    estimate = {p["id"]: p for g in data["groups"] for p in g["panels"]}["est_u"]
    assert [(tr["label"], tr["time"]) for tr in estimate["traces"]] == [("true", 1), ("estimate", 0)]
    error = {p["id"]: p for g in data["groups"] for p in g["panels"]}["est_error"]["traces"][0]["values"]
    assert np.allclose(error, 0.001 * np.sqrt(3), rtol=1e-3)               # est = truth + 1 mm per axis
    assert log["motor_unit"] == "rad/s"


def test_a_log_without_truth_or_modes_shows_neither(imported_log):
    data = payload(read_flights([imported_log]), 2000, "t")
    assert list(panel_ids(data)) == ["Position (NED)", "Attitude", "Motors"]
    assert panel_ids(data)["Position (NED)"] == ["x", "y", "z"]
    [x] = [p for g in data["groups"] for p in g["panels"] if p["id"] == "x"]
    assert [tr["label"] for tr in x["traces"]] == ["measured"]                 # no target logged
    [log] = data["logs"]
    assert log["modes"] == [] and log["waypoints"] == [] and log["truth"] is None
    assert log["gaps"] == 1 and log["longest_gap_s"] == pytest.approx(0.21)
    assert log["motor_unit"] == "thrust_poly 0…65535"


def test_a_long_log_is_drawn_every_kth_row_with_its_gap_still_a_break(tmp_path):
    path = write_imported(tmp_path / "long.csv", rows=5000, hole=slice(2000, 2300))
    data = payload(read_flights([path]), 500, "t")
    [log] = data["logs"]
    assert log["stride"] == 10 and log["shown"] <= 500 and log["rows"] == 4700
    times = data["times"][log["time"]]
    assert times[0] == 0.0 and times[-1] == pytest.approx(49.99)
    assert times.count(None) == 1                                            # the 3 s hole, once
    assert len(log["path"]["north"]) == len(times)


def test_several_logs_are_overlaid_one_trace_per_log_and_their_times_start_at_zero(tmp_path):
    a = write_sitl(tmp_path / "a")
    b = write_imported(tmp_path / "b.csv")
    data = payload(read_flights([a, b]), 2000, "t")
    assert [log["name"] for log in data["logs"]] == ["flight-1", "b"]
    [x] = [p for g in data["groups"] for p in g["panels"] if p["id"] == "x"]
    assert [(tr["log"], tr["label"]) for tr in x["traces"]] == \
        [(0, "measured"), (0, "target"), (1, "measured")]
    assert all(data["times"][log["time"]][0] == 0.0 for log in data["logs"])
    [m1] = [p for g in data["groups"] for p in g["panels"] if p["id"] == "m1"]
    assert m1["label"] == "motor 1 [each log's actuator unit]"


def test_the_page_is_one_file_that_asks_for_nothing_and_embeds_its_data(sitl_log, tmp_path):
    out = write_page(tmp_path / "page" / "flight.html", [sitl_log], ViewConfig(title="a </script> title"))
    page = out.read_text()
    assert "default-src 'none'" in page                                      # the browser fetches nothing
    assert not re.search(r"\b(src|href)\s*=", page)                          # and nothing links out
    assert set(re.findall(r"https?://[^\s\"')]+", page)) == {"http://www.w3.org/2000/svg"}   # a namespace
    assert "<title>a &lt;/script&gt; title</title>" in page
    data = embedded_data(page)
    assert data["title"] == "a </script> title"                              # escaped as <\/ inside the JSON
    assert data == payload(read_flights([sitl_log]), ViewConfig().max_points, "a </script> title")
    assert out.stat().st_size < 600_000
    assert not list(out.parent.glob(".*partial"))


def test_the_page_refuses_a_folder_an_input_and_too_few_points_before_writing(sitl_log, tmp_path):
    with pytest.raises(ValueError, match="is a folder"):
        write_page(tmp_path, [sitl_log])
    with pytest.raises(ValueError, match="the same file as the input"):
        write_page(sitl_log.with_suffix(".json"), [sitl_log])               # its sidecar
    with pytest.raises(ValueError, match="the same file as the input"):
        write_page(sitl_log.parent.parent / "truth.csv", [sitl_log])        # its truth
    with pytest.raises(ValueError, match="max_points 1"):
        write_page(tmp_path / "p.html", [sitl_log], ViewConfig(max_points=1))
    with pytest.raises(FlightLogError, match="missing.csv"):
        write_page(tmp_path / "p.html", [tmp_path / "missing.csv"])
    assert not (tmp_path / "p.html").exists()


def test_a_runtime_log_whose_truth_is_not_the_simulators_is_shown_without_one(sitl_log):
    truth = sitl_log.parent.parent / "truth.csv"
    truth.with_suffix(".json").write_text(json.dumps({"kind": "simulated"}))
    [flight] = read_flights([sitl_log])
    assert flight.truth is None
    assert "Estimate against truth" not in panel_ids(payload([flight], 2000, "t"))


def test_the_runtime_modes_unnamed_in_the_sidecar_are_numbered(tmp_path):
    path = write_sitl(tmp_path / "s")
    side = json.loads(path.with_suffix(".json").read_text())
    del side["modes"]
    path.with_suffix(".json").write_text(json.dumps(side))
    [log] = payload(read_flights([path]), 2000, "t")["logs"]
    assert [m[2] for m in log["modes"]] == ["mode 0", "mode 1", "mode 2", "mode 3"]
